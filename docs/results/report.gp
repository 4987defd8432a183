# Written by hbeam-report; run from this directory: gnuplot report.gp
set terminal pngcairo size 1400,820 font ',10'
set grid
set format x '%.1s%c'
set xtics 500000
set output 'training_by_group.png'
set multiplot layout 2,3 title 'Training: mean team return of the ended episodes, moving average of 20 logged values'
set xlabel 'environment steps'
set ylabel 'team return'
set key outside right top vertical
set title '6 plates'
plot 'training_rmappo_6.dat' using 1:3 with lines lw 2 lc rgb '#d62728' title 'rMAPPO', 'training_mappo_6.dat' using 1:3 with lines lw 2 lc rgb '#1f77b4' title 'MAPPO', 'training_rmappo_ppo_6.dat' using 1:3 with lines lw 2 lc rgb '#8c564b' title 'rMAPPO (PPO only)', 'training_maddpg_6.dat' using 1:3 with lines lw 2 lc rgb '#ff7f0e' title 'MADDPG' , 'training_masac_6.dat' using 1:3 with lines lw 2 lc rgb '#9467bd' title 'MASAC'
set title '7 plates'
plot 'training_rmappo_7.dat' using 1:3 with lines lw 2 lc rgb '#d62728' title 'rMAPPO', 'training_mappo_7.dat' using 1:3 with lines lw 2 lc rgb '#1f77b4' title 'MAPPO', 'training_rmappo_ppo_7.dat' using 1:3 with lines lw 2 lc rgb '#8c564b' title 'rMAPPO (PPO only)', 'training_maddpg_7.dat' using 1:3 with lines lw 2 lc rgb '#ff7f0e' title 'MADDPG' , 'training_masac_7.dat' using 1:3 with lines lw 2 lc rgb '#9467bd' title 'MASAC'
set title '8 plates'
plot 'training_rmappo_8.dat' using 1:3 with lines lw 2 lc rgb '#d62728' title 'rMAPPO', 'training_mappo_8.dat' using 1:3 with lines lw 2 lc rgb '#1f77b4' title 'MAPPO', 'training_rmappo_ppo_8.dat' using 1:3 with lines lw 2 lc rgb '#8c564b' title 'rMAPPO (PPO only)', 'training_maddpg_8.dat' using 1:3 with lines lw 2 lc rgb '#ff7f0e' title 'MADDPG' , 'training_masac_8.dat' using 1:3 with lines lw 2 lc rgb '#9467bd' title 'MASAC'
set title '9 plates'
plot 'training_rmappo_9.dat' using 1:3 with lines lw 2 lc rgb '#d62728' title 'rMAPPO', 'training_mappo_9.dat' using 1:3 with lines lw 2 lc rgb '#1f77b4' title 'MAPPO', 'training_rmappo_ppo_9.dat' using 1:3 with lines lw 2 lc rgb '#8c564b' title 'rMAPPO (PPO only)', 'training_maddpg_9.dat' using 1:3 with lines lw 2 lc rgb '#ff7f0e' title 'MADDPG' , 'training_masac_9.dat' using 1:3 with lines lw 2 lc rgb '#9467bd' title 'MASAC'
set title '10 plates'
plot 'training_rmappo_10.dat' using 1:3 with lines lw 2 lc rgb '#d62728' title 'rMAPPO', 'training_mappo_10.dat' using 1:3 with lines lw 2 lc rgb '#1f77b4' title 'MAPPO', 'training_rmappo_ppo_10.dat' using 1:3 with lines lw 2 lc rgb '#8c564b' title 'rMAPPO (PPO only)', 'training_maddpg_10.dat' using 1:3 with lines lw 2 lc rgb '#ff7f0e' title 'MADDPG' , 'training_masac_10.dat' using 1:3 with lines lw 2 lc rgb '#9467bd' title 'MASAC'
unset multiplot
set terminal pngcairo size 1200,600 font ',10'
set output 'validation.png'
set title 'Validation during training: makespan over LB of the mean policy (failed jobs at the 2500-step cap)'
set xlabel 'environment steps'
set ylabel 'makespan / LB'
set logscale y
set ytics (1, 1.1, 1.2, 1.5, 2, 3, 5, 10, 20, 50)
set format y '%g'
set key top right
plot 'validation_rmappo.dat' using 1:2 with linespoints lw 2 pt 7 ps 0.5 lc rgb '#d62728' title 'rMAPPO', 'validation_mappo.dat' using 1:2 with linespoints lw 2 pt 7 ps 0.5 lc rgb '#1f77b4' title 'MAPPO', 'validation_rmappo_ppo.dat' using 1:2 with linespoints lw 2 pt 7 ps 0.5 lc rgb '#8c564b' title 'rMAPPO (PPO only)', 'validation_maddpg.dat' using 1:2 with linespoints lw 2 pt 7 ps 0.5 lc rgb '#ff7f0e' title 'MADDPG' , 'validation_masac.dat' using 1:2 with linespoints lw 2 pt 7 ps 0.5 lc rgb '#9467bd' title 'MASAC'
unset logscale y
set ytics autofreq
set terminal pngcairo size 1400,820 font ',10'
set output 'completion_boxplot.png'
set multiplot layout 2,3 title 'Completion time per job in steps of 0.1 s (a failed job counts at 2500 steps)'
set style fill solid 0.4 border -1
set style boxplot outliers pointtype 7
set pointsize 0.4
set boxwidth 0.6
unset key
set xlabel ''
set ylabel 'steps (log scale)'
set logscale y
set format y '%g'
set yrange [270:2750]
set ytics (100, 200, 300, 400, 500, 600, 700, 800, 1000, 1500, 2000, 2500, 3000, 5000)
set offsets 0, 0, graph 0.05, graph 0.05
set xrange [0.5:7.5]
set xtics ('fixed' 1, 'planner' 2, 'rMAPPO' 3, 'MAPPO' 4, 'rMAPPO (PPO only)' 5, 'MADDPG' 6, 'MASAC' 7) rotate by 30 right
set title '6 plates'
plot 'makespans_6.dat' using (1):1 with boxplot lc rgb '#7f7f7f', 'makespans_6.dat' using (2):2 with boxplot lc rgb '#2ca02c', 'makespans_6.dat' using (3):3 with boxplot lc rgb '#d62728', 'makespans_6.dat' using (4):4 with boxplot lc rgb '#1f77b4', 'makespans_6.dat' using (5):5 with boxplot lc rgb '#8c564b', 'makespans_6.dat' using (6):6 with boxplot lc rgb '#ff7f0e', 'makespans_6.dat' using (7):7 with boxplot lc rgb '#9467bd'
set title '7 plates'
plot 'makespans_7.dat' using (1):1 with boxplot lc rgb '#7f7f7f', 'makespans_7.dat' using (2):2 with boxplot lc rgb '#2ca02c', 'makespans_7.dat' using (3):3 with boxplot lc rgb '#d62728', 'makespans_7.dat' using (4):4 with boxplot lc rgb '#1f77b4', 'makespans_7.dat' using (5):5 with boxplot lc rgb '#8c564b', 'makespans_7.dat' using (6):6 with boxplot lc rgb '#ff7f0e', 'makespans_7.dat' using (7):7 with boxplot lc rgb '#9467bd'
set title '8 plates'
plot 'makespans_8.dat' using (1):1 with boxplot lc rgb '#7f7f7f', 'makespans_8.dat' using (2):2 with boxplot lc rgb '#2ca02c', 'makespans_8.dat' using (3):3 with boxplot lc rgb '#d62728', 'makespans_8.dat' using (4):4 with boxplot lc rgb '#1f77b4', 'makespans_8.dat' using (5):5 with boxplot lc rgb '#8c564b', 'makespans_8.dat' using (6):6 with boxplot lc rgb '#ff7f0e', 'makespans_8.dat' using (7):7 with boxplot lc rgb '#9467bd'
set title '9 plates'
plot 'makespans_9.dat' using (1):1 with boxplot lc rgb '#7f7f7f', 'makespans_9.dat' using (2):2 with boxplot lc rgb '#2ca02c', 'makespans_9.dat' using (3):3 with boxplot lc rgb '#d62728', 'makespans_9.dat' using (4):4 with boxplot lc rgb '#1f77b4', 'makespans_9.dat' using (5):5 with boxplot lc rgb '#8c564b', 'makespans_9.dat' using (6):6 with boxplot lc rgb '#ff7f0e', 'makespans_9.dat' using (7):7 with boxplot lc rgb '#9467bd'
set title '10 plates'
plot 'makespans_10.dat' using (1):1 with boxplot lc rgb '#7f7f7f', 'makespans_10.dat' using (2):2 with boxplot lc rgb '#2ca02c', 'makespans_10.dat' using (3):3 with boxplot lc rgb '#d62728', 'makespans_10.dat' using (4):4 with boxplot lc rgb '#1f77b4', 'makespans_10.dat' using (5):5 with boxplot lc rgb '#8c564b', 'makespans_10.dat' using (6):6 with boxplot lc rgb '#ff7f0e', 'makespans_10.dat' using (7):7 with boxplot lc rgb '#9467bd'
unset multiplot
unset logscale y
set yrange [*:*]
set ytics autofreq
set xrange [*:*]
set xtics autofreq
set offsets 0, 0, 0, 0
set key
set terminal pngcairo size 1200,600 font ',10'
set output 'team_reward.png'
set title 'Mean team return per job (sum of the team reward over the episode)'
set xlabel 'plates'
set ylabel 'team return'
set key outside right top vertical
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set xtics nomirror
set yrange [*:0]
plot 'team_reward.dat' using 2:xtic(1) lc rgb '#7f7f7f' title 'fixed', '' using 3 lc rgb '#2ca02c' title 'planner', '' using 4 lc rgb '#d62728' title 'rMAPPO', '' using 5 lc rgb '#1f77b4' title 'MAPPO', '' using 6 lc rgb '#8c564b' title 'rMAPPO (PPO only)', '' using 7 lc rgb '#ff7f0e' title 'MADDPG', '' using 8 lc rgb '#9467bd' title 'MASAC'
