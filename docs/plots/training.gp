# Training curves from hbeam-train's CSV logs: rMAPPO against MAPPO (the paper's figures 11 and 12).
# Run by `make plots`; reads models/<algo>.hbm.csv and models/<algo>.hbm.groups.csv.
set datafile separator ','
set terminal pngcairo size 1200,800 font ',11'
set key bottom right
set grid

set output 'docs/training_reward.png'
set title 'Mean team return of the episodes ended in each iteration'
set xlabel 'environment steps'
set ylabel 'team return'
plot 'models/rmappo.hbm.csv' using 2:4 with lines lw 2 title 'rMAPPO', \
     'models/mappo.hbm.csv' using 2:4 with lines lw 2 title 'MAPPO'

set output 'docs/training_value_loss.png'
set title 'Critic loss (normalised values)'
set ylabel 'value loss'
set logscale y
plot 'models/rmappo.hbm.csv' using 2:8 with lines lw 2 title 'rMAPPO', \
     'models/mappo.hbm.csv' using 2:8 with lines lw 2 title 'MAPPO'
unset logscale y

set output 'docs/training_validation.png'
set title 'Validation: makespan over LB of the mean policy (failed jobs at the 2500-step cap)'
set ylabel 'makespan / LB'
set yrange [1:2]
plot 'models/rmappo.hbm.csv' using 2:($15 > 0 ? $15 : 1/0) with linespoints lw 2 title 'rMAPPO', \
     'models/mappo.hbm.csv' using 2:($15 > 0 ? $15 : 1/0) with linespoints lw 2 title 'MAPPO'
unset yrange

# Per plate count, 6 to 10 (the paper's five groups): return of the ended episodes.
set output 'docs/training_reward_by_group.png'
set multiplot layout 2,3 title 'Team return per plate count: rMAPPO (solid) and MAPPO (dashed)'
do for [n=6:10] {
  set title sprintf('%d plates', n)
  unset key
  plot 'models/rmappo.hbm.groups.csv' using ($3 == n ? $2 : 1/0):5 with points pt 7 ps 0.3 lc 1, \
       'models/mappo.hbm.groups.csv' using ($3 == n ? $2 : 1/0):5 with points pt 6 ps 0.3 lc 2
}
unset multiplot

# The imitation phase (hbeam-train --imitate): mean squared error of the action means against the
# lowest-first rule's actions, on the active steps of each iteration's rollouts.
set output 'docs/training_imitation_loss.png'
set title 'Imitation: squared error of the action means against the teacher'
set xlabel 'environment steps'
set ylabel 'mean squared error'
set logscale y
set key top right
plot 'models/rmappo.hbm.csv' using 2:($17 == 1 ? $7 : 1/0) with lines lw 2 title 'rMAPPO', \
     'models/mappo.hbm.csv' using 2:($17 == 1 ? $7 : 1/0) with lines lw 2 title 'MAPPO'
unset logscale y
