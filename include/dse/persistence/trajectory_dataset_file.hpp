#pragma once
// Trajectory datasets on disk: loading and saving dse::TrajectoryDataset
// (dse/data/trajectory_dataset.hpp) as NumPy or CSV files.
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
// Saving is atomic (dse/io/atomic_file.hpp).

#include <cmath>
#include <filesystem>
#include <string>
#include <string_view>
#include <utility>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/io/csv.hpp"
#include "dse/io/npy.hpp"
#include "dse/io/npz.hpp"
#include "dse/io/read_file.hpp"

namespace dse {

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

namespace detail {

struct TrajectoryDatasetFile {
  static TrajectoryDataset fromFile(Batch<double> trajectories, Index horizon, TrajectoryMetadata metadata,
                                    const std::filesystem::path& path, const DatasetLoadOptions& options) {
    const std::string file = path.string();
    TrajectoryDataset out(TrajectoryDataset::Unchecked{}, std::move(trajectories), horizon, std::move(metadata));
    out.check(file, true);
    const Index d = out.dof();
    if (options.expected_dof > 0 && d != options.expected_dof)
      throw ParseError(formatMessage(file, ": ", d, " joints per waypoint, expected ", options.expected_dof,
                                     " (DatasetLoadOptions::expected_dof)"));
    if (options.lower_limits.size() > 0) {
      if (options.lower_limits.size() != d)
        throw ParseError(formatMessage(file, ": ", d, " joints per waypoint, the joint limits have ",
                                       options.lower_limits.size(), " (DatasetLoadOptions::lower_limits)"));
      for (Index i = 0; i < out.count(); ++i)
        for (Index c = 0; c < out.trajectories().cols(); ++c) {
          const Index j = c % d;
          const double q = out.trajectories()(i, c);
          if (q < options.lower_limits[j] || q > options.upper_limits[j])
            throw ParseError(formatMessage(
                file, ": trajectory ", i, ", waypoint ", c / d, ", joint ", j,
                out.jointNames().empty() ? "" : " (" + out.jointNames()[static_cast<std::size_t>(j)] + ")", " = ", q,
                " rad is outside its limits [", options.lower_limits[j], ", ", options.upper_limits[j], "]"));
        }
    }
    return out;
  }

  // read_bytes() gives the file's contents, only once the options and the extension are valid.
  template <class ReadBytes>
  static TrajectoryDataset decode(const std::filesystem::path& path, const DatasetLoadOptions& options,
                                  ReadBytes&& read_bytes) {
    const std::string file = path.string();
    const Eigen::VectorXd& lo = options.lower_limits;
    const Eigen::VectorXd& hi = options.upper_limits;
    if (options.expected_dof < 0)
      throw InvalidArgument(formatMessage("DatasetLoadOptions::expected_dof = ", options.expected_dof, " is negative"));
    if (lo.size() != hi.size())
      throw InvalidArgument(
          formatMessage("DatasetLoadOptions: ", lo.size(), " lower and ", hi.size(), " upper limits"));
    for (Index j = 0; j < lo.size(); ++j)
      if (std::isnan(lo[j]) || std::isnan(hi[j]) || lo[j] > hi[j])
        throw InvalidArgument(
            formatMessage("DatasetLoadOptions: joint ", j, " limits [", lo[j], ", ", hi[j], "] are not an interval"));

    const std::string extension = path.extension().string();
    TrajectoryMetadata metadata = options.defaults;
    // An array shaped (count, horizon, dof) of numbers, as a count x (horizon * dof) batch.
    static constexpr const char* kAxisNames[] = {"trajectories", "waypoints", "joints"};
    const auto trajectoryArray = [&](const NpyArray& array, const std::string& what) {
      if (array.dtype() == NpyDtype::kUnicode)
        throw ParseError(formatMessage(what, ": holds strings, expected float32 or float64 trajectories"));
      if (array.rank() != 3)
        throw ParseError(formatMessage(what, ": shape ", array.shapeString(), " is not (count, horizon, dof)"));
      for (int axis = 0; axis < 3; ++axis)
        if (array.shape()[static_cast<std::size_t>(axis)] < 1)
          throw ParseError(formatMessage(what, ": shape ", array.shapeString(), " has no ", kAxisNames[axis]));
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
        throw ParseError(formatMessage(file, ": no 'trajectories' member (members: ", archive.keyList(), ")"));
      Batch<double> batch = trajectoryArray(*array, file + ":trajectories.npy");
      const auto member = [&](const char* key, NpyDtype dtype, Index rank) -> const NpyArray* {
        const NpyArray* m = archive.find(key);
        if (m == nullptr) return nullptr;
        const bool numeric = m->dtype() != NpyDtype::kUnicode;
        if ((dtype == NpyDtype::kUnicode ? numeric : !numeric) || m->rank() != rank)
          throw ParseError(formatMessage(file, ": member '", key, "' must be ", rank == 0 ? "a 0-d " : "a 1-D ",
                                         dtype == NpyDtype::kUnicode ? "str" : "float", " array, got shape ",
                                         m->shapeString(), " of ", toString(m->dtype())));
        return m;
      };
      if (const NpyArray* m = member("robot", NpyDtype::kUnicode, 0)) metadata.robot = m->values<std::string>()[0];
      if (const NpyArray* m = member("skill", NpyDtype::kUnicode, 0)) metadata.skill = m->values<std::string>()[0];
      if (const NpyArray* m = member("dt", NpyDtype::kFloat64, 0)) metadata.dt = m->toBatch<double>()(0, 0);
      if (const NpyArray* m = member("joint_names", NpyDtype::kUnicode, 1))
        metadata.joint_names = m->values<std::string>();
      return fromFile(std::move(batch), array->shape()[1], std::move(metadata), path, options);
    }
    if (extension == ".csv") {
      TrajectoryCsv table = parseTrajectoryCsv(read_bytes(), file);
      if (!table.joint_names.empty()) metadata.joint_names = std::move(table.joint_names);
      return fromFile(std::move(table.trajectories), table.horizon, std::move(metadata), path, options);
    }
    throw InvalidArgument(
        formatMessage(file, ": unknown dataset extension '", extension, "' (expected .npy, .npz or .csv)"));
  }
};

}  // namespace detail

// Loads a .npy, .npz or .csv file (see the top of this header) and checks it against `options`.
// Throws InvalidArgument for another extension or inconsistent options, IoError if the file
// cannot be read, ParseError for anything wrong with its contents.
[[nodiscard]] inline TrajectoryDataset loadTrajectoryDataset(const std::filesystem::path& path,
                                                             const DatasetLoadOptions& options = {}) {
  return detail::TrajectoryDatasetFile::decode(path, options, [&] { return readFile(path); });
}

// The same for the file's contents already in memory: `bytes` are read as the format of path's
// extension, and `path` names them in messages. Errors as loadTrajectoryDataset, without IoError.
[[nodiscard]] inline TrajectoryDataset parseTrajectoryDataset(std::string_view bytes, const std::filesystem::path& path,
                                                              const DatasetLoadOptions& options = {}) {
  return detail::TrajectoryDatasetFile::decode(path, options, [&] { return bytes; });
}

// Writes the dataset atomically as .npy (float64, no metadata), .npz (float64 and all metadata)
// or .csv (float64 bit for bit and joint names), after the extension. Throws InvalidArgument for
// another extension, IoError if the file cannot be written.
inline void saveTrajectoryDataset(const TrajectoryDataset& dataset, const std::filesystem::path& path) {
  const std::string extension = path.extension().string();
  const NpyArray::Shape shape{dataset.count(), dataset.horizon(), dataset.dof()};
  if (extension == ".npy") {
    writeNpy(path, dataset.trajectories(), shape);
  } else if (extension == ".npz") {
    NpzArchive archive;
    archive.add("trajectories", NpyArray::fromMatrix(dataset.trajectories(), shape));
    archive.add("robot", NpyArray::string(dataset.metadata().robot));
    archive.add("skill", NpyArray::string(dataset.metadata().skill));
    archive.add("dt", NpyArray::scalar(dataset.metadata().dt));
    if (!dataset.metadata().joint_names.empty())
      archive.add("joint_names", NpyArray({dataset.dof()}, std::vector<std::string>(dataset.metadata().joint_names)));
    writeNpz(path, archive);
  } else if (extension == ".csv") {
    writeTrajectoryCsv(path, dataset.trajectories(), dataset.horizon(), dataset.metadata().joint_names);
  } else {
    throw InvalidArgument(
        formatMessage(path.string(), ": unknown dataset extension '", extension, "' (expected .npy, .npz or .csv)"));
  }
}

}  // namespace dse
