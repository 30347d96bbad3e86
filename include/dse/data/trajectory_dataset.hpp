#pragma once
// A set of joint-space trajectories of one robot and skill: demonstrations, or samples to compare
// with them.
//
// Storage: count trajectories of `horizon` waypoints of `dof` joint positions [rad], as one
// Batch<double> of count x (horizon * dof), waypoint-major rows (dse/batch.hpp): entry (i, k*dof + j)
// is joint j at waypoint k of trajectory i. Every dataset holds at least one trajectory of at least
// one waypoint of at least one joint, and only finite numbers.
//
// Files (.npy, .npz, .csv) are read and written by dse/persistence/trajectory_dataset_file.hpp.
//
// A TrajectoryDataset is a value type; const member functions are safe to call concurrently.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <unordered_set>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/finite_scan.hpp"
#include "dse/io/csv_field.hpp"
#include "dse/rng.hpp"

namespace dse {

struct TrajectoryMetadata {
  std::string robot;                     // e.g. "fr3"; empty when unknown
  std::string skill;                     // e.g. "circle"; empty when unknown
  double dt = 0.0;                       // seconds between waypoints; 0 when unknown
  std::vector<std::string> joint_names;  // dof names, or empty when unnamed

  friend bool operator==(const TrajectoryMetadata&, const TrajectoryMetadata&) = default;
};

struct DatasetSplit;

namespace detail {
struct TrajectoryDatasetFile;  // dse/persistence/trajectory_dataset_file.hpp
}  // namespace detail

class TrajectoryDataset {
 public:
  // Takes count x (horizon * dof) trajectories. Throws DimensionMismatch unless count >= 1,
  // horizon >= 1 and the columns are horizon whole waypoints of >= 1 joint (or joint_names has
  // other than 0 or dof entries), InvalidArgument for a non-finite position, a negative or
  // non-finite dt, or an empty, duplicate or CSV-unsafe (comma, quote, control character) joint name.
  TrajectoryDataset(Batch<double> trajectories, Index horizon, TrajectoryMetadata metadata = {})
      : trajectories_(std::move(trajectories)), horizon_(horizon), metadata_(std::move(metadata)) {
    check("TrajectoryDataset", false);
  }

  [[nodiscard]] Index count() const { return trajectories_.rows(); }
  [[nodiscard]] Index horizon() const { return horizon_; }
  [[nodiscard]] Index dof() const { return trajectories_.cols() / horizon_; }

  [[nodiscard]] const Batch<double>& trajectories() const { return trajectories_; }

  // Trajectory i as horizon x dof (row k = waypoint k), a view into the dataset.
  [[nodiscard]] Eigen::Map<const Batch<double>> trajectory(Index i) const {
    if (i < 0 || i >= count())
      throw InvalidArgument(formatMessage("TrajectoryDataset::trajectory: index ", i, " not in [0, ", count(), ")"));
    return {trajectories_.row(i).data(), horizon_, dof()};
  }

  // Each trajectory's first waypoint, count x dof: the configuration a policy starts from.
  [[nodiscard]] Batch<double> observations() const { return trajectories_.leftCols(dof()); }

  // The trajectories converted to Scalar, e.g. trajectoriesAs<float>() for single-precision training.
  template <class Scalar>
  [[nodiscard]] Batch<Scalar> trajectoriesAs() const {
    return trajectories_.cast<Scalar>();
  }

  [[nodiscard]] const TrajectoryMetadata& metadata() const { return metadata_; }
  [[nodiscard]] const std::string& robot() const { return metadata_.robot; }
  [[nodiscard]] const std::string& skill() const { return metadata_.skill; }
  [[nodiscard]] double dt() const { return metadata_.dt; }
  [[nodiscard]] const std::vector<std::string>& jointNames() const { return metadata_.joint_names; }

  // Replaces the metadata; the same checks as the constructor.
  void setMetadata(TrajectoryMetadata metadata) {
    std::swap(metadata_, metadata);
    try {
      check("TrajectoryDataset::setMetadata", false);
    } catch (...) {
      std::swap(metadata_, metadata);
      throw;
    }
  }

  // Appends other's trajectories after this one's. Throws DimensionMismatch unless horizon and dof
  // agree, InvalidArgument if a metadata field known to both differs (unknown fields are taken
  // from `other`). Leaves *this unchanged when it throws.
  void append(const TrajectoryDataset& other) {
    const TrajectoryDataset* parts[] = {this, &other};
    *this = concatenatePointers(parts);
  }

  // The datasets one after another, with the rules of append. Throws InvalidArgument if empty.
  [[nodiscard]] static TrajectoryDataset concatenate(std::span<const TrajectoryDataset> datasets) {
    std::vector<const TrajectoryDataset*> parts;
    parts.reserve(datasets.size());
    for (const auto& d : datasets) parts.push_back(&d);
    return concatenatePointers(parts);
  }

  // The trajectories at `indices`, in that order (repeats allowed), with the same metadata.
  // Throws InvalidArgument for an empty list or an index outside [0, count()).
  [[nodiscard]] TrajectoryDataset select(std::span<const Index> indices) const {
    if (indices.empty()) throw InvalidArgument("TrajectoryDataset::select: no indices (a dataset is never empty)");
    Batch<double> out(static_cast<Index>(indices.size()), trajectories_.cols());
    for (std::size_t r = 0; r < indices.size(); ++r) {
      const Index i = indices[r];
      if (i < 0 || i >= count())
        throw InvalidArgument(
            formatMessage("TrajectoryDataset::select: index ", i, " (entry ", r, ") not in [0, ", count(), ")"));
      out.row(static_cast<Index>(r)) = trajectories_.row(i);
    }
    return {std::move(out), horizon_, metadata_};
  }

  // A random split into held_out_count held-out trajectories and the rest for training, each in
  // dataset order. The choice depends only on (count(), held_out_count, seed), drawn with dse::Rng.
  // Throws InvalidArgument unless 1 <= held_out_count < count().
  [[nodiscard]] DatasetSplit split(Index held_out_count, std::uint64_t seed) const;

 private:
  friend struct detail::TrajectoryDatasetFile;

  struct Unchecked {};
  TrajectoryDataset(Unchecked, Batch<double> trajectories, Index horizon, TrajectoryMetadata metadata)
      : trajectories_(std::move(trajectories)), horizon_(horizon), metadata_(std::move(metadata)) {}

  static TrajectoryDataset concatenatePointers(std::span<const TrajectoryDataset* const> parts);
  static TrajectoryMetadata mergedMetadata(const TrajectoryMetadata& a, const TrajectoryMetadata& b);

  // Validates the invariants. `context` starts each message; a file's problems are ParseErrors.
  void check(const std::string& context, bool from_file) const {
    const auto fail = [&](bool dimension, const auto&... what) {
      const std::string text = formatMessage(context, ": ", what...);
      if (from_file) throw ParseError(text);
      if (dimension) throw DimensionMismatch(text);
      throw InvalidArgument(text);
    };
    if (trajectories_.rows() < 1) fail(true, "no trajectories (count must be >= 1)");
    if (horizon_ < 1) fail(true, "horizon ", horizon_, " must be >= 1");
    if (trajectories_.cols() < horizon_ || trajectories_.cols() % horizon_ != 0)
      fail(true, trajectories_.cols(), " columns are not ", horizon_, " waypoints of >= 1 joint");
    const Index d = dof();
    if (const auto bad = firstNonFinite(trajectories_))
      fail(false, "trajectory ", bad->row, ", waypoint ", bad->col / d, ", joint ", bad->col % d, " is ",
           trajectories_(bad->row, bad->col), ", not finite");
    if (!std::isfinite(metadata_.dt) || metadata_.dt < 0.0)
      fail(false, "dt = ", metadata_.dt, " s must be finite and >= 0 (0 when unknown)");
    const auto& names = metadata_.joint_names;
    if (!names.empty() && static_cast<Index>(names.size()) != d)
      fail(true, names.size(), " joint names for ", d, " joints");
    std::unordered_set<std::string_view> seen;
    for (const auto& name : names) {
      if (const char* problem = detail::csvNameProblem(name)) fail(false, "joint name '", name, "' ", problem);
      if (!seen.insert(name).second) fail(false, "joint name '", name, "' appears twice");
    }
  }

  Batch<double> trajectories_;
  Index horizon_;
  TrajectoryMetadata metadata_;
};

// The two parts of TrajectoryDataset::split and where each trajectory came from.
struct DatasetSplit {
  TrajectoryDataset train;
  TrajectoryDataset held_out;
  std::vector<Index> train_indices;     // ascending indices into the split dataset
  std::vector<Index> held_out_indices;  // ascending
};

// ---- Implementation --------------------------------------------------------------------------

inline TrajectoryMetadata TrajectoryDataset::mergedMetadata(const TrajectoryMetadata& a, const TrajectoryMetadata& b) {
  TrajectoryMetadata out = a;
  const auto clash = [](const char* field, const auto& x, const auto& y) {
    throw InvalidArgument(formatMessage("TrajectoryDataset::concatenate: ", field, " differs (", x, " vs ", y, ")"));
  };
  if (out.robot.empty())
    out.robot = b.robot;
  else if (!b.robot.empty() && b.robot != out.robot)
    clash("robot", out.robot, b.robot);
  if (out.skill.empty())
    out.skill = b.skill;
  else if (!b.skill.empty() && b.skill != out.skill)
    clash("skill", out.skill, b.skill);
  if (out.dt == 0.0)
    out.dt = b.dt;
  else if (b.dt != 0.0 && b.dt != out.dt)
    clash("dt", out.dt, b.dt);
  if (out.joint_names.empty())
    out.joint_names = b.joint_names;
  else if (!b.joint_names.empty() && b.joint_names != out.joint_names)
    clash("joint_names", out.joint_names.front() + ", ...", b.joint_names.front() + ", ...");
  return out;
}

inline TrajectoryDataset TrajectoryDataset::concatenatePointers(std::span<const TrajectoryDataset* const> parts) {
  if (parts.empty()) throw InvalidArgument("TrajectoryDataset::concatenate: no datasets");
  const TrajectoryDataset& first = *parts.front();
  TrajectoryMetadata metadata = first.metadata_;
  Index rows = 0;
  for (std::size_t p = 0; p < parts.size(); ++p) {
    const TrajectoryDataset& part = *parts[p];
    if (part.horizon_ != first.horizon_ || part.dof() != first.dof())
      throw DimensionMismatch(formatMessage("TrajectoryDataset::concatenate: dataset ", p, " has horizon ",
                                            part.horizon_, " and dof ", part.dof(), ", dataset 0 horizon ",
                                            first.horizon_, " and dof ", first.dof()));
    metadata = mergedMetadata(metadata, part.metadata_);
    rows += part.count();
  }
  Batch<double> out(rows, first.trajectories_.cols());
  Index row = 0;
  for (const TrajectoryDataset* part : parts) {
    out.middleRows(row, part->count()) = part->trajectories_;
    row += part->count();
  }
  return {std::move(out), first.horizon_, std::move(metadata)};
}

inline DatasetSplit TrajectoryDataset::split(Index held_out_count, std::uint64_t seed) const {
  if (held_out_count < 1 || held_out_count >= count())
    throw InvalidArgument(formatMessage("TrajectoryDataset::split: held_out_count ", held_out_count, " not in [1, ",
                                        count() - 1, "] for ", count(), " trajectories"));
  // The first held_out_count entries of a partial Fisher-Yates shuffle are a uniform random subset.
  std::vector<Index> order(static_cast<std::size_t>(count()));
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<Index>(i);
  Rng rng(seed);
  for (std::size_t i = 0; i < static_cast<std::size_t>(held_out_count); ++i)
    std::swap(order[i], order[i + rng.below(order.size() - i)]);
  std::vector<Index> held(order.begin(), order.begin() + held_out_count);
  std::vector<Index> train(order.begin() + held_out_count, order.end());
  std::sort(held.begin(), held.end());
  std::sort(train.begin(), train.end());
  return DatasetSplit{select(train), select(held), std::move(train), std::move(held)};
}

}  // namespace dse
