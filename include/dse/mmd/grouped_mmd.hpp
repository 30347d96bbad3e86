#pragma once
// GroupedMmdFkObjective: a weighted sum of MMD^2_u-FK terms, each between one consecutive group of
// sample rows and its own target set:
//
//   f(X) = sum_g w_g MMD^2_u(X[rows of g], Y_g)
//
// The held-out weight search scores a composition this way: the samples drawn from the start of
// held-out demonstration j, by a composition whose few-shot member never saw demonstration j,
// against that demonstration alone (Y_g = {y_j}: the point mass, see MmdFkObjective), so the sum is
// the cross-validated kernel score of the composition's conditional distribution, a strictly
// proper scoring rule (Gneiting & Raftery 2007) — stacking's criterion for mixture weights.
//
// Same interface as MmdFkObjective (value, valueAndGradient with a Workspace), so that
// ComposedMmdObjective can sample for either. Evaluation is const; one Workspace per thread.

#include <cmath>
#include <cstddef>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/mmd/mmd.hpp"

namespace dse {

template <Kernel K>
class GroupedMmdFkObjective {
 public:
  struct Group {
    MmdFkObjective<K> target;  // against its own target set
    Index rows = 0;            // >= 2 consecutive sample rows
    double weight = 1.0;
  };

  class Workspace {
    friend class GroupedMmdFkObjective;
    typename MmdFkObjective<K>::Workspace mmd_;
  };

  // InvalidArgument for no groups, a group of fewer than 2 rows, or a weight that is not finite.
  explicit GroupedMmdFkObjective(std::vector<Group> groups) : groups_(std::move(groups)) {
    if (groups_.empty()) throw InvalidArgument("GroupedMmdFkObjective: no groups");
    for (std::size_t g = 0; g < groups_.size(); ++g) {
      if (groups_[g].rows < 2)
        throw InvalidArgument(
            formatMessage("GroupedMmdFkObjective: group ", g, " has ", groups_[g].rows, " rows; MMD^2_u needs >= 2"));
      if (!std::isfinite(groups_[g].weight))
        throw InvalidArgument(formatMessage("GroupedMmdFkObjective: group ", g, " has weight ", groups_[g].weight));
      rows_ += groups_[g].rows;
    }
  }

  [[nodiscard]] const std::vector<Group>& groups() const { return groups_; }
  // The sample rows the groups cover, in order.
  [[nodiscard]] Index numRows() const { return rows_; }

  // f(X); samples: numRows() x featureDim. Throws DimensionMismatch for another number of rows, and
  // as MmdFkObjective::value.
  [[nodiscard]] double value(ConstBatchRef<double> samples, Workspace& ws) const {
    checkRows(samples.rows());
    double sum = 0.0;
    Index begin = 0;
    for (const Group& g : groups_) {
      sum += g.weight * g.target.value(samples.middleRows(begin, g.rows), ws.mmd_);
      begin += g.rows;
    }
    return sum;
  }

  // f(X) and gradient = df/dX (samples' shape). Throws as value(), and DimensionMismatch if the
  // gradient is not samples' shape.
  double valueAndGradient(ConstBatchRef<double> samples, BatchRef<double> gradient, Workspace& ws) const {
    checkRows(samples.rows());
    if (gradient.rows() != samples.rows() || gradient.cols() != samples.cols())
      throw DimensionMismatch(formatMessage("GroupedMmdFkObjective: gradient is ", gradient.rows(), " x ",
                                            gradient.cols(), ", samples are ", samples.rows(), " x ", samples.cols()));
    double sum = 0.0;
    Index begin = 0;
    for (const Group& g : groups_) {
      auto rows = gradient.middleRows(begin, g.rows);
      sum += g.weight * g.target.valueAndGradient(samples.middleRows(begin, g.rows), rows, ws.mmd_);
      rows *= g.weight;
      begin += g.rows;
    }
    return sum;
  }

 private:
  void checkRows(Index rows) const {
    if (rows != rows_)
      throw DimensionMismatch(formatMessage("GroupedMmdFkObjective: ", rows, " sample rows, the groups cover ", rows_));
  }

  std::vector<Group> groups_;
  Index rows_ = 0;
};

}  // namespace dse
