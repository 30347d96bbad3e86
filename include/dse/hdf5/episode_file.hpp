#pragma once
// Joint-position trajectories from robomimic's HDF5 episode files, resampled to a policy's horizon
// (target dse::hdf5, header dse/hdf5.hpp: Debian's libhdf5-dev through its C API; outside the
// Eigen-only core, and built only where CMake finds HDF5).
//
//   const dse::Hdf5Episodes e = dse::readHdf5Episodes("demo.hdf5", "robot0_joint_pos", 32);
//   e.dataset        // a TrajectoryDataset: one trajectory an episode, 32 waypoints of dof joints
//   e.resampled_by   // EpisodeTiming::kTime or kPhase
//
// The layout (robomimic's): data/demo_<k>/obs/<key>, one 2-D dataset of float or integer joint
// positions [rad] shaped (T_k, dof) an episode, the episodes in the numeric order of k (other
// members of data/ are ignored). Time stamps, where recorded: the first of obs/timestamp,
// obs/timestamps, demo_<k>/timestamp and demo_<k>/timestamps that exists, T_k numbers of any shape.
// Each episode is resampled to `horizon` waypoints by resampleEpisode (dse/data/
// episode_resampling.hpp): in time when every episode has time stamps (EpisodeTiming::kAutomatic),
// else in phase; kTime requires them, kPhase ignores them. This is python/dse/episodes.py's
// read_episodes: the same file gives the same trajectories (tests/hdf5: bit for bit here, 1e-12 required).
//
// Errors name the file, the dataset (e.g. data/demo_3/obs/robot0_joint_pos) and the value:
//   IoError          a missing or unreadable file;
//   ParseError       not an HDF5 file (or a directory: zarr replay buffers are read in Python,
//                    python3 -m dse.convert_episodes), no data/ group, no demo_<k>, no such key,
//                    not a numeric dataset, a shape other than (samples, dof) or with no samples,
//                    episodes of different dof or of another dof than DatasetLoadOptions::
//                    expected_dof, one sample for more than one waypoint, a non-finite position
//                    or one outside the joint limits, kTime without time stamps, time stamps of
//                    another count, not finite or not strictly increasing, a dataset HDF5 cannot
//                    read (a compression filter it lacks);
//   InvalidArgument  horizon < 1, an empty key or one with '/', bad DatasetLoadOptions, and a
//                    declared size the machine's memory cannot hold (dse/memory_budget.hpp: the
//                    check comes before the allocation, so an absurd shape allocates nothing).
// The reader holds one episode's samples at a time, besides the result. Calls are serialised on a
// lock of dse's; HDF5's error printing is off while they run.

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/data/episode_resampling.hpp"
#include "dse/data/trajectory_dataset.hpp"
#include "dse/error.hpp"
#include "dse/memory_budget.hpp"
#include "dse/persistence/trajectory_dataset_file.hpp"

namespace dse {

struct Hdf5EpisodeOptions {
  // kAutomatic: in time when every episode has time stamps, else in phase.
  EpisodeTiming timing = EpisodeTiming::kAutomatic;
  // expected_dof and the joint limits are checked on every sample in the file (before
  // resampling); `defaults` is the dataset's metadata.
  DatasetLoadOptions dataset;
};

struct Hdf5Episodes {
  TrajectoryDataset dataset;          // count x (horizon * dof), one trajectory an episode
  EpisodeTiming resampled_by;         // kTime or kPhase
  std::vector<std::string> episodes;  // each episode's group, "data/demo_<k>", in dataset order
  std::vector<Index> lengths;         // each episode's number of samples in the file
};

namespace detail::hdf5 {

inline std::mutex& lock() {
  static std::mutex m;
  return m;
}

// An HDF5 identifier, closed by `close` when it goes.
class Handle {
 public:
  using Close = herr_t (*)(hid_t);
  Handle(hid_t id, Close close) : id_(id), close_(close) {}
  Handle(Handle&& other) noexcept : id_(std::exchange(other.id_, -1)), close_(other.close_) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle& operator=(Handle&&) = delete;
  ~Handle() {
    if (id_ >= 0) close_(id_);
  }
  [[nodiscard]] hid_t get() const { return id_; }
  [[nodiscard]] bool valid() const { return id_ >= 0; }

 private:
  hid_t id_;
  Close close_;
};

// HDF5 prints its error stack to stderr by default; dse reports errors itself.
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &function_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, function_, data_); }

 private:
  H5E_auto2_t function_ = nullptr;
  void* data_ = nullptr;
};

// The innermost message of HDF5's error stack (what went wrong, not where), and the stack cleared.
inline std::string lastError() {
  std::string out;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_DOWNWARD,
      [](unsigned, const H5E_error2_t* e, void* text) -> herr_t {
        if (e != nullptr && e->desc != nullptr) *static_cast<std::string*>(text) = e->desc;
        return 0;
      },
      &out);
  H5Eclear2(H5E_DEFAULT);
  return out.empty() ? "no reason given" : out;
}

// True when `name` (one path component) names an existing object in the group.
inline bool hasObject(hid_t group, const std::string& name) {
  return H5Lexists(group, name.c_str(), H5P_DEFAULT) > 0 && H5Oexists_by_name(group, name.c_str(), H5P_DEFAULT) > 0;
}

// The names of the group's links in name order.
inline std::vector<std::string> linkNames(hid_t group, const std::string& where) {
  H5G_info_t info;
  if (H5Gget_info(group, &info) < 0)
    throw ParseError(formatMessage(where, ": HDF5 cannot list the group (", lastError(), ")"));
  checkMemoryBudget(where, "links", static_cast<Index>(std::min<hsize_t>(info.nlinks, 1ull << 62)), 64);
  std::vector<std::string> names;
  names.reserve(static_cast<std::size_t>(info.nlinks));
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t size = H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (size < 0) throw ParseError(formatMessage(where, ": HDF5 cannot name link ", i, " (", lastError(), ")"));
    std::string name(static_cast<std::size_t>(size) + 1, '\0');
    H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT);
    name.resize(static_cast<std::size_t>(size));
    names.push_back(std::move(name));
  }
  return names;
}

// "['a', 'b']", as Python prints a list of names.
inline std::string nameList(const std::vector<std::string>& names) {
  std::string out = "[";
  for (std::size_t i = 0; i < names.size(); ++i) out += (i ? ", '" : "'") + names[i] + "'";
  return out + "]";
}

// The digits of k in "demo_<k>" (one or more ASCII digits), or empty for another name.
inline std::string_view demoDigits(std::string_view name) {
  constexpr std::string_view prefix = "demo_";
  if (name.size() <= prefix.size() || name.substr(0, prefix.size()) != prefix) return {};
  const std::string_view digits = name.substr(prefix.size());
  for (const char c : digits)
    if (c < '0' || c > '9') return {};
  return digits;
}

// a < b as numbers, for digit strings of any length.
inline bool digitsLess(std::string_view a, std::string_view b) {
  const auto strip = [](std::string_view s) {
    const std::size_t nonzero = s.find_first_not_of('0');
    return nonzero == std::string_view::npos ? std::string_view{} : s.substr(nonzero);
  };
  a = strip(a);
  b = strip(b);
  return a.size() != b.size() ? a.size() < b.size() : a < b;
}

// A numeric dataset's shape, from its declared dataspace (no data read).
struct DatasetShape {
  std::vector<hsize_t> dims;
  [[nodiscard]] std::string text() const {
    std::string out = "(";
    for (std::size_t i = 0; i < dims.size(); ++i) out += (i ? ", " : "") + std::to_string(dims[i]);
    return out + (dims.size() == 1 ? ",)" : ")");
  }
  [[nodiscard]] hsize_t points() const {
    hsize_t n = 1;
    for (const hsize_t d : dims) n = d != 0 && n > std::numeric_limits<hsize_t>::max() / d ? 0 : n * d;
    return n;
  }
};

// Opens `path` (from the file's root) as a dataset of floats or integers; ParseError naming it
// otherwise.
inline Handle openNumeric(hid_t file, const std::string& path, const std::string& where, DatasetShape& shape) {
  Handle object(H5Oopen(file, path.c_str(), H5P_DEFAULT), H5Oclose);
  if (!object.valid() || H5Iget_type(object.get()) != H5I_DATASET)
    throw ParseError(formatMessage(where, ": ", path, " is not a dataset"));
  Handle dataset(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!dataset.valid()) throw ParseError(formatMessage(where, ": ", path, ": HDF5 cannot open it (", lastError(), ")"));
  const Handle type(H5Dget_type(dataset.get()), H5Tclose);
  const H5T_class_t kind = type.valid() ? H5Tget_class(type.get()) : H5T_NO_CLASS;
  if (kind != H5T_FLOAT && kind != H5T_INTEGER) {
    const char* names[] = {"integers",    "floats",           "times",      "strings",           "bit fields",
                           "opaque data", "compound records", "references", "enums (booleans?)", "variable-length data",
                           "arrays"};
    const int k = static_cast<int>(kind);
    throw ParseError(formatMessage(where, ": ", path, " holds ", k >= 0 && k < 11 ? names[k] : "data of no class",
                                   ", expected floats or integers"));
  }
  const Handle space(H5Dget_space(dataset.get()), H5Sclose);
  if (space.valid() && H5Sget_simple_extent_type(space.get()) == H5S_NULL)
    throw ParseError(formatMessage(where, ": ", path, " holds no data (a null dataspace)"));
  const int rank = space.valid() ? H5Sget_simple_extent_ndims(space.get()) : -1;
  if (rank < 0) throw ParseError(formatMessage(where, ": ", path, ": HDF5 cannot read its shape (", lastError(), ")"));
  shape.dims.assign(static_cast<std::size_t>(rank), 0);
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), shape.dims.data(), nullptr);
  return dataset;
}

// Reads all of a dataset checked by openNumeric into `out` (points doubles), converted by HDF5.
inline void readDoubles(hid_t dataset, double* out, const std::string& path, const std::string& where) {
  if (H5Dread(dataset, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) < 0)
    throw ParseError(formatMessage(where, ": ", path, ": HDF5 cannot read it (", lastError(),
                                   "; a compression filter this libhdf5 lacks?)"));
}

struct Episode {
  std::string group;      // data/demo_<k>
  std::string positions;  // data/demo_<k>/obs/<key>
  std::string times;      // the time stamps' dataset, or empty
  Index samples = 0;
  Index dof = 0;
};

}  // namespace detail::hdf5

// Every episode of `key` in the robomimic file at `path`, resampled to `horizon` waypoints (the
// file's comment above says how, and which errors it gives).
[[nodiscard]] inline Hdf5Episodes readHdf5Episodes(const std::filesystem::path& path, const std::string& key,
                                                   Index horizon, const Hdf5EpisodeOptions& options = {}) {
  using namespace detail::hdf5;
  const std::string file = path.string();
  const DatasetLoadOptions& load = options.dataset;
  if (horizon < 1) throw InvalidArgument(formatMessage("readHdf5Episodes: ", file, ": horizon = ", horizon, " < 1"));
  if (key.empty() || key == "." || key.find('/') != std::string::npos)
    throw InvalidArgument(
        formatMessage("readHdf5Episodes: ", file, ": key '", key, "' must be one name under data/demo_<k>/obs/"));
  if (load.expected_dof < 0)
    throw InvalidArgument(formatMessage("DatasetLoadOptions::expected_dof = ", load.expected_dof, " is negative"));
  const Eigen::VectorXd &lo = load.lower_limits, &hi = load.upper_limits;
  if (lo.size() != hi.size())
    throw InvalidArgument(formatMessage("DatasetLoadOptions: ", lo.size(), " lower and ", hi.size(), " upper limits"));
  for (Index j = 0; j < lo.size(); ++j)
    if (std::isnan(lo[j]) || std::isnan(hi[j]) || lo[j] > hi[j])
      throw InvalidArgument(
          formatMessage("DatasetLoadOptions: joint ", j, " limits [", lo[j], ", ", hi[j], "] are not an interval"));

  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw IoError(formatMessage(file, ": no such file"));
  if (std::filesystem::is_directory(path, ec))
    throw ParseError(formatMessage(file,
                                   ": a directory, not an HDF5 file (a Diffusion Policy zarr replay buffer is "
                                   "read on the Python side: python3 -m dse.convert_episodes)"));
  if (!std::ifstream(path, std::ios::binary)) throw IoError(formatMessage(file, ": cannot be opened for reading"));

  const std::lock_guard<std::mutex> guard(lock());
  const QuietErrors quiet;
  if (H5Fis_hdf5(file.c_str()) <= 0) {
    H5Eclear2(H5E_DEFAULT);
    throw ParseError(formatMessage(file, ": not an HDF5 file"));
  }
  const Handle h5(H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!h5.valid()) throw ParseError(formatMessage(file, ": HDF5 cannot open it (", lastError(), ")"));
  const hid_t f = h5.get();

  // Pass 1: the episodes, their shapes and their time stamps' datasets, from the file's metadata.
  const auto group = [&](const std::string& at, const std::string& what) {
    Handle object(H5Oopen(f, at.c_str(), H5P_DEFAULT), H5Oclose);
    if (!object.valid() || H5Iget_type(object.get()) != H5I_GROUP)
      throw ParseError(formatMessage(file, ": ", at, " is not a group", what));
    return Handle(H5Gopen2(f, at.c_str(), H5P_DEFAULT), H5Gclose);
  };
  if (!hasObject(f, "data"))
    throw ParseError(formatMessage(file, ": no group 'data' (robomimic's layout: data/demo_<k>/obs/<key>)"));
  const Handle data = group("data", " (robomimic's layout: data/demo_<k>/obs/<key>)");
  std::vector<std::string> demos;
  for (std::string& name : linkNames(data.get(), file + ": data"))
    if (!demoDigits(name).empty()) demos.push_back(std::move(name));
  std::stable_sort(demos.begin(), demos.end(),
                   [](const std::string& a, const std::string& b) { return digitsLess(demoDigits(a), demoDigits(b)); });
  if (demos.empty()) throw ParseError(formatMessage(file, ": data/ holds no demo_<k> group"));

  constexpr const char* kTimeKeys[] = {"timestamp", "timestamps"};
  std::vector<Episode> episodes;
  std::string unstamped;  // the first episode without time stamps
  for (const std::string& name : demos) {
    Episode e;
    e.group = "data/" + name;
    const Handle demo = group(e.group, "");
    if (!hasObject(demo.get(), "obs"))
      throw ParseError(
          formatMessage(file, ": ", e.group, " has no group 'obs' (robomimic's layout: ", e.group, "/obs/", key, ")"));
    const std::string obs_path = e.group + "/obs";
    const Handle obs = group(obs_path, "");
    if (!hasObject(obs.get(), key))
      throw ParseError(formatMessage(file, ": ", obs_path, " has no '", key, "' (it has ",
                                     nameList(linkNames(obs.get(), file + ": " + obs_path)), ")"));
    e.positions = obs_path + "/" + key;
    DatasetShape shape;
    openNumeric(f, e.positions, file, shape);
    if (shape.dims.size() != 2)
      throw ParseError(formatMessage(file, ": ", e.positions, ": shape ", shape.text(), " is not (samples, dof)"));
    constexpr auto kMax = static_cast<hsize_t>(std::numeric_limits<Index>::max() / 8);
    if (shape.dims[0] > kMax || shape.dims[1] > kMax / 8)
      throw InvalidArgument(
          formatMessage(file, ": ", e.positions, ": shape ", shape.text(), " would need more than 2^63 bytes"));
    e.samples = static_cast<Index>(shape.dims[0]);
    e.dof = static_cast<Index>(shape.dims[1]);
    if (e.samples < 1 || e.dof < 1)
      throw ParseError(formatMessage(file, ": ", e.positions, ": shape ", shape.text(), " has no ",
                                     e.samples < 1 ? "samples" : "joints"));
    const Episode& first = episodes.empty() ? e : episodes.front();
    if (e.dof != first.dof)
      throw ParseError(formatMessage(file, ": ", e.positions, ": shape ", shape.text(), ": ", e.dof, " joints, ",
                                     first.positions, " has ", first.dof));
    if (load.expected_dof > 0 && e.dof != load.expected_dof)
      throw ParseError(formatMessage(file, ": ", e.positions, ": shape ", shape.text(), ": ", e.dof,
                                     " joints per sample, expected ", load.expected_dof,
                                     " (the robot's; DatasetLoadOptions::expected_dof)"));
    if (lo.size() > 0 && lo.size() != e.dof)
      throw ParseError(formatMessage(file, ": ", e.positions, ": ", e.dof, " joints per sample, the joint limits have ",
                                     lo.size(), " (DatasetLoadOptions::lower_limits)"));
    if (e.samples == 1 && horizon != 1)
      throw ParseError(formatMessage(file, ": ", e.positions, ": 1 sample cannot be resampled to ", horizon,
                                     " waypoints (an episode needs at least 2)"));
    checkMemoryBudget(file + ": " + e.positions, "samples", e.samples, e.dof * static_cast<Index>(sizeof(double)));
    // python/dse/episodes.py's _time_key: the first of the names in obs/, then in the demo's group.
    for (const auto& [where, at] : {std::pair{obs.get(), obs_path}, std::pair{demo.get(), e.group}}) {
      for (const char* t : kTimeKeys)
        if (e.times.empty() && hasObject(where, t)) e.times = at + "/" + t;
    }
    if (e.times.empty() && unstamped.empty()) unstamped = e.group;
    episodes.push_back(std::move(e));
  }
  const bool stamped = unstamped.empty();
  if (options.timing == EpisodeTiming::kTime && !stamped)
    throw ParseError(formatMessage(file, ": ", unstamped, " has no time stamps (timestamp or timestamps in ", unstamped,
                                   "/obs or ", unstamped, ")"));
  const bool in_time = options.timing == EpisodeTiming::kAutomatic ? stamped : options.timing == EpisodeTiming::kTime;

  const Index count = static_cast<Index>(episodes.size()), dof = episodes.front().dof;
  if (horizon > std::numeric_limits<Index>::max() / 8 / dof)
    throw InvalidArgument(formatMessage("readHdf5Episodes: ", file, ": horizon = ", horizon, " of ", dof,
                                        " joints would need more than 2^63 bytes"));
  checkMemoryBudget("readHdf5Episodes: " + file, "trajectories", count,
                    horizon * dof * static_cast<Index>(sizeof(double)));

  // Pass 2: one episode at a time, read, checked and resampled into its row.
  Batch<double> out(count, horizon * dof);
  std::vector<Index> lengths;
  std::vector<std::string> names;
  Batch<double> q;
  std::vector<double> times;
  for (Index i = 0; i < count; ++i) {
    const Episode& e = episodes[static_cast<std::size_t>(i)];
    DatasetShape shape;
    {
      const Handle dataset = openNumeric(f, e.positions, file, shape);
      q.resize(e.samples, e.dof);
      readDoubles(dataset.get(), q.data(), e.positions, file);
    }
    if (const auto bad = firstNonFinite(q))
      throw ParseError(formatMessage(file, ": ", e.positions, ": sample ", bad->row, ", joint ", bad->col, " is ",
                                     q(bad->row, bad->col)));
    if (lo.size() > 0)
      for (Index s = 0; s < e.samples; ++s)
        for (Index j = 0; j < e.dof; ++j)
          if (q(s, j) < lo[j] || q(s, j) > hi[j])
            throw ParseError(formatMessage(file, ": ", e.positions, ": sample ", s, ", joint ", j, " = ", q(s, j),
                                           " rad is outside its limits [", lo[j], ", ", hi[j], "]"));
    times.clear();
    if (in_time) {
      const Handle dataset = openNumeric(f, e.times, file, shape);
      if (shape.points() != static_cast<hsize_t>(e.samples))
        throw ParseError(formatMessage(file, ": ", e.times, ": ", shape.text(), " is ", shape.points(),
                                       " time stamps for the ", e.samples, " samples of ", e.positions));
      times.resize(static_cast<std::size_t>(e.samples));
      readDoubles(dataset.get(), times.data(), e.times, file);
      for (std::size_t s = 1; s < times.size(); ++s)
        if (!std::isfinite(times[s]) || !(times[s] - times[s - 1] > 0.0))
          throw ParseError(formatMessage(file, ": ", e.times, ": time stamps must increase strictly, sample ", s,
                                         " has ", times[s], " after ", times[s - 1]));
      if (!std::isfinite(times[0]))
        throw ParseError(formatMessage(file, ": ", e.times, ": time stamps must be finite, sample 0 has ", times[0]));
    }
    const Batch<double> resampled = resampleEpisode(q, horizon, times, file + ": " + e.group);
    out.row(i) = Eigen::Map<const Eigen::Matrix<double, 1, Eigen::Dynamic>>(resampled.data(), horizon * dof);
    lengths.push_back(e.samples);
    names.push_back(e.group);
  }
  return Hdf5Episodes{TrajectoryDataset(std::move(out), horizon, load.defaults),
                      in_time ? EpisodeTiming::kTime : EpisodeTiming::kPhase, std::move(names), std::move(lengths)};
}

}  // namespace dse
