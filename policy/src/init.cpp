#include "hbeam/policy/init.hpp"

#include <Eigen/QR>
#include <algorithm>

namespace hbeam::policy {

Mat<double> orthogonal_matrix(Index rows, Index cols, double gain, Rng& rng) {
  const Index tall = std::max(rows, cols);
  const Index thin = std::min(rows, cols);
  // Draw row by row in the layout torch uses (rows x cols, transposed when wide).
  Mat<double> g(rows, cols);
  for (Index i = 0; i < rows; ++i) {
    for (Index j = 0; j < cols; ++j) g(i, j) = rng.normal();
  }
  const Mat<double> a = rows < cols ? Mat<double>(g.transpose()) : g;  // tall x thin
  const Eigen::HouseholderQR<Mat<double>> qr(a);
  Mat<double> q = qr.householderQ() * Mat<double>::Identity(tall, thin);
  const Mat<double> r = qr.matrixQR().topRows(thin).template triangularView<Eigen::Upper>();
  for (Index j = 0; j < thin; ++j) {
    if (r(j, j) < 0.0) q.col(j) = -q.col(j);
  }
  q *= gain;
  if (rows < cols) return q.transpose();
  return q;
}

}  // namespace hbeam::policy
