#pragma once
// A set of joint-space trajectories of one robot and skill: demonstrations, or samples to compare
// with them.
//
// Storage: count trajectories of `horizon` waypoints of `dof` joint positions [rad], as one
// Batch<double> of count x (horizon * dof), waypoint-major rows (dse/batch.hpp): entry (i, k*dof + j)
// is joint j at waypoint k of trajectory i. Every dataset holds at least one trajectory of at least
// one waypoint of at least one joint, and only finite numbers.
//
// Files, chosen by extension:
//   .npy  one float32 or float64 array shaped (count, horizon, dof), as np.save writes it; nothing
//         else, so the metadata comes from DatasetLoadOptions::defaults (and is not saved)
//   .npz  np.savez(path, trajectories=array, robot="fr3", skill="circle", dt=0.05,
//                  joint_names=["fr3_joint1", ...])
//         "trajectories" as for .npy is required; the others are optional: robot and skill 0-d
//         str, dt a 0-d float (seconds, >= 0), joint_names a 1-D str array of dof names. Members
//         with other keys are ignored. Saving writes all of them (joint_names when named).
//   .csv  the trajectory CSV of dse/io/csv.hpp; it carries joint names only
// Loading validates everything and throws dse::ParseError naming the file and the offending
// trajectory/waypoint/joint or member; a missing or unreadable file is a dse::IoError.
//
// A TrajectoryDataset is a value type; const member functions are safe to call concurrently.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <unordered_set>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/io/csv.hpp"
#include "dse/io/npy.hpp"
#include "dse/io/npz.hpp"
#include "dse/io/read_file.hpp"
#include "dse/rng.hpp"

namespace dse {

struct TrajectoryMetadata {
  std::string robot;                     // e.g. "fr3"; empty when unknown
  std::string skill;                     // e.g. "circle"; empty when unknown
  double dt = 0.0;                       // seconds between waypoints; 0 when unknown
  std::vector<std::string> joint_names;  // dof names, or empty when unnamed

  friend bool operator==(const TrajectoryMetadata&, const TrajectoryMetadata&) = default;
};

struct DatasetLoadOptions {
  // > 0: the file must hold exactly this many joints per waypoint (the robot's dof).
  Index expected_dof = 0;
  // Both empty (no check), or both dof entries [rad] with lower <= upper (+-inf for an unlimited
  // joint): every position must lie in [lower, upper].
  Eigen::VectorXd lower_limits;
  Eigen::VectorXd upper_limits;
  // The metadata a file does not carry (.npy carries none, .csv only joint names).
  TrajectoryMetadata defaults;
};

struct DatasetSplit;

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

  // Loads a .npy, .npz or .csv file (see the top of this header) and checks it against `options`.
  // Throws InvalidArgument for another extension or inconsistent options, IoError if the file
  // cannot be read, ParseError for anything wrong with its contents.
  [[nodiscard]] static TrajectoryDataset load(const std::filesystem::path& path, const DatasetLoadOptions& options = {});
  // The same for the file's contents already in memory: `bytes` are read as the format of path's
  // extension, and `path` names them in messages. Errors as load, without IoError.
  [[nodiscard]] static TrajectoryDataset parse(std::string_view bytes, const std::filesystem::path& path,
                                               const DatasetLoadOptions& options = {});

  // Writes the dataset atomically as .npy (float64, no metadata), .npz (float64 and all metadata)
  // or .csv (float64 bit for bit and joint names), after the extension. Throws InvalidArgument for
  // another extension, IoError if the file cannot be written.
  void save(const std::filesystem::path& path) const;

  [[nodiscard]] Index count() const { return trajectories_.rows(); }
  [[nodiscard]] Index horizon() const { return horizon_; }
  [[nodiscard]] Index dof() const { return trajectories_.cols() / horizon_; }

  [[nodiscard]] const Batch<double>& trajectories() const { return trajectories_; }

  // Trajectory i as horizon x dof (row k = waypoint k), a view into the dataset.
  [[nodiscard]] Eigen::Map<const Batch<double>> trajectory(Index i) const {
    if (i < 0 || i >= count())
      throw InvalidArgument(detail::message("TrajectoryDataset::trajectory: index ", i, " not in [0, ", count(), ")"));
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
        throw InvalidArgument(detail::message("TrajectoryDataset::select: index ", i, " (entry ", r, ") not in [0, ",
                                              count(), ")"));
      out.row(static_cast<Index>(r)) = trajectories_.row(i);
    }
    return {std::move(out), horizon_, metadata_};
  }

  // A random split into held_out_count held-out trajectories and the rest for training, each in
  // dataset order. The choice depends only on (count(), held_out_count, seed), drawn with dse::Rng.
  // Throws InvalidArgument unless 1 <= held_out_count < count().
  [[nodiscard]] DatasetSplit split(Index held_out_count, std::uint64_t seed) const;

 private:
  struct Unchecked {};
  TrajectoryDataset(Unchecked, Batch<double> trajectories, Index horizon, TrajectoryMetadata metadata)
      : trajectories_(std::move(trajectories)), horizon_(horizon), metadata_(std::move(metadata)) {}

  static TrajectoryDataset concatenatePointers(std::span<const TrajectoryDataset* const> parts);
  static TrajectoryMetadata mergedMetadata(const TrajectoryMetadata& a, const TrajectoryMetadata& b);

  // Validates the invariants. `context` starts each message; a file's problems are ParseErrors.
  void check(const std::string& context, bool from_file) const {
    const auto fail = [&](bool dimension, const auto&... what) {
      const std::string text = detail::message(context, ": ", what...);
      if (from_file) throw ParseError(text);
      if (dimension) throw DimensionMismatch(text);
      throw InvalidArgument(text);
    };
    if (trajectories_.rows() < 1) fail(true, "no trajectories (count must be >= 1)");
    if (horizon_ < 1) fail(true, "horizon ", horizon_, " must be >= 1");
    if (trajectories_.cols() < horizon_ || trajectories_.cols() % horizon_ != 0)
      fail(true, trajectories_.cols(), " columns are not ", horizon_, " waypoints of >= 1 joint");
    const Index d = dof();
    if (!trajectories_.allFinite()) {
      for (Index i = 0; i < count(); ++i)
        for (Index c = 0; c < trajectories_.cols(); ++c)
          if (!std::isfinite(trajectories_(i, c)))
            fail(false, "trajectory ", i, ", waypoint ", c / d, ", joint ", c % d, " is ", trajectories_(i, c),
                 ", not finite");
    }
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

  static TrajectoryDataset fromFile(Batch<double> trajectories, Index horizon, TrajectoryMetadata metadata,
                                    const std::filesystem::path& path, const DatasetLoadOptions& options);
  // load and parse: read_bytes() gives the file's contents, only once the options and the extension are valid.
  template <class ReadBytes>
  static TrajectoryDataset decode(const std::filesystem::path& path, const DatasetLoadOptions& options,
                                  ReadBytes&& read_bytes);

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
    throw InvalidArgument(detail::message("TrajectoryDataset::concatenate: ", field, " differs (", x, " vs ", y, ")"));
  };
  if (out.robot.empty()) out.robot = b.robot;
  else if (!b.robot.empty() && b.robot != out.robot) clash("robot", out.robot, b.robot);
  if (out.skill.empty()) out.skill = b.skill;
  else if (!b.skill.empty() && b.skill != out.skill) clash("skill", out.skill, b.skill);
  if (out.dt == 0.0) out.dt = b.dt;
  else if (b.dt != 0.0 && b.dt != out.dt) clash("dt", out.dt, b.dt);
  if (out.joint_names.empty()) out.joint_names = b.joint_names;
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
      throw DimensionMismatch(detail::message("TrajectoryDataset::concatenate: dataset ", p, " has horizon ",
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
    throw InvalidArgument(detail::message("TrajectoryDataset::split: held_out_count ", held_out_count, " not in [1, ",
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

inline TrajectoryDataset TrajectoryDataset::fromFile(Batch<double> trajectories, Index horizon,
                                                     TrajectoryMetadata metadata, const std::filesystem::path& path,
                                                     const DatasetLoadOptions& options) {
  const std::string file = path.string();
  TrajectoryDataset out(Unchecked{}, std::move(trajectories), horizon, std::move(metadata));
  out.check(file, true);
  const Index d = out.dof();
  if (options.expected_dof > 0 && d != options.expected_dof)
    throw ParseError(detail::message(file, ": ", d, " joints per waypoint, expected ", options.expected_dof,
                                     " (DatasetLoadOptions::expected_dof)"));
  if (options.lower_limits.size() > 0) {
    if (options.lower_limits.size() != d)
      throw ParseError(detail::message(file, ": ", d, " joints per waypoint, the joint limits have ",
                                       options.lower_limits.size(), " (DatasetLoadOptions::lower_limits)"));
    for (Index i = 0; i < out.count(); ++i)
      for (Index c = 0; c < out.trajectories_.cols(); ++c) {
        const Index j = c % d;
        const double q = out.trajectories_(i, c);
        if (q < options.lower_limits[j] || q > options.upper_limits[j])
          throw ParseError(detail::message(file, ": trajectory ", i, ", waypoint ", c / d, ", joint ", j,
                                           out.jointNames().empty() ? "" : " (" + out.jointNames()[static_cast<std::size_t>(j)] + ")",
                                           " = ", q, " rad is outside its limits [", options.lower_limits[j], ", ",
                                           options.upper_limits[j], "]"));
      }
  }
  return out;
}

inline TrajectoryDataset TrajectoryDataset::load(const std::filesystem::path& path, const DatasetLoadOptions& options) {
  return decode(path, options, [&] { return readFile(path); });
}

inline TrajectoryDataset TrajectoryDataset::parse(std::string_view bytes, const std::filesystem::path& path,
                                                  const DatasetLoadOptions& options) {
  return decode(path, options, [&] { return bytes; });
}

template <class ReadBytes>
TrajectoryDataset TrajectoryDataset::decode(const std::filesystem::path& path, const DatasetLoadOptions& options,
                                            ReadBytes&& read_bytes) {
  const std::string file = path.string();
  const Eigen::VectorXd& lo = options.lower_limits;
  const Eigen::VectorXd& hi = options.upper_limits;
  if (options.expected_dof < 0)
    throw InvalidArgument(detail::message("DatasetLoadOptions::expected_dof = ", options.expected_dof, " is negative"));
  if (lo.size() != hi.size())
    throw InvalidArgument(detail::message("DatasetLoadOptions: ", lo.size(), " lower and ", hi.size(), " upper limits"));
  for (Index j = 0; j < lo.size(); ++j)
    if (std::isnan(lo[j]) || std::isnan(hi[j]) || lo[j] > hi[j])
      throw InvalidArgument(detail::message("DatasetLoadOptions: joint ", j, " limits [", lo[j], ", ", hi[j],
                                            "] are not an interval"));

  const std::string extension = path.extension().string();
  TrajectoryMetadata metadata = options.defaults;
  // An array shaped (count, horizon, dof) of numbers, as a count x (horizon * dof) batch.
  static constexpr const char* kAxisNames[] = {"trajectories", "waypoints", "joints"};
  const auto trajectoryArray = [&](const NpyArray& array, const std::string& what) {
    if (array.dtype() == NpyDtype::kUnicode)
      throw ParseError(detail::message(what, ": holds strings, expected float32 or float64 trajectories"));
    if (array.rank() != 3)
      throw ParseError(detail::message(what, ": shape ", array.shapeString(), " is not (count, horizon, dof)"));
    for (int axis = 0; axis < 3; ++axis)
      if (array.shape()[static_cast<std::size_t>(axis)] < 1)
        throw ParseError(detail::message(what, ": shape ", array.shapeString(), " has no ",
                                         kAxisNames[axis]));
    return array.toBatch<double>();
  };

  if (extension == ".npy") {
    const NpyArray array = parseNpy(read_bytes(), file);
    Batch<double> batch = trajectoryArray(array, file);
    return fromFile(std::move(batch), array.shape()[1], std::move(metadata), path, options);
  }
  if (extension == ".npz") {
    const NpzArchive archive = parseNpz(read_bytes(), file);
    const NpyArray* array = archive.find("trajectories");
    if (array == nullptr)
      throw ParseError(detail::message(file, ": no 'trajectories' member (members: ", archive.keyList(), ")"));
    Batch<double> batch = trajectoryArray(*array, file + ":trajectories.npy");
    const auto member = [&](const char* key, NpyDtype dtype, Index rank) -> const NpyArray* {
      const NpyArray* m = archive.find(key);
      if (m == nullptr) return nullptr;
      const bool numeric = m->dtype() != NpyDtype::kUnicode;
      if ((dtype == NpyDtype::kUnicode ? numeric : !numeric) || m->rank() != rank)
        throw ParseError(detail::message(file, ": member '", key, "' must be ",
                                         rank == 0 ? "a 0-d " : "a 1-D ", dtype == NpyDtype::kUnicode ? "str" : "float",
                                         " array, got shape ", m->shapeString(), " of ", toString(m->dtype())));
      return m;
    };
    if (const NpyArray* m = member("robot", NpyDtype::kUnicode, 0)) metadata.robot = m->values<std::string>()[0];
    if (const NpyArray* m = member("skill", NpyDtype::kUnicode, 0)) metadata.skill = m->values<std::string>()[0];
    if (const NpyArray* m = member("dt", NpyDtype::kFloat64, 0)) metadata.dt = m->toBatch<double>()(0, 0);
    if (const NpyArray* m = member("joint_names", NpyDtype::kUnicode, 1)) metadata.joint_names = m->values<std::string>();
    return fromFile(std::move(batch), array->shape()[1], std::move(metadata), path, options);
  }
  if (extension == ".csv") {
    TrajectoryCsv table = parseTrajectoryCsv(read_bytes(), file);
    if (!table.joint_names.empty()) metadata.joint_names = std::move(table.joint_names);
    return fromFile(std::move(table.trajectories), table.horizon, std::move(metadata), path, options);
  }
  throw InvalidArgument(detail::message(file, ": unknown dataset extension '", extension, "' (expected .npy, .npz or .csv)"));
}

inline void TrajectoryDataset::save(const std::filesystem::path& path) const {
  const std::string extension = path.extension().string();
  const NpyArray::Shape shape{count(), horizon_, dof()};
  if (extension == ".npy") {
    writeNpy(path, trajectories_, shape);
  } else if (extension == ".npz") {
    NpzArchive archive;
    archive.add("trajectories", NpyArray::fromMatrix(trajectories_, shape));
    archive.add("robot", NpyArray::string(metadata_.robot));
    archive.add("skill", NpyArray::string(metadata_.skill));
    archive.add("dt", NpyArray::scalar(metadata_.dt));
    if (!metadata_.joint_names.empty())
      archive.add("joint_names", NpyArray({dof()}, std::vector<std::string>(metadata_.joint_names)));
    writeNpz(path, archive);
  } else if (extension == ".csv") {
    writeTrajectoryCsv(path, trajectories_, horizon_, metadata_.joint_names);
  } else {
    throw InvalidArgument(detail::message(path.string(), ": unknown dataset extension '", extension,
                                          "' (expected .npy, .npz or .csv)"));
  }
}

}  // namespace dse
