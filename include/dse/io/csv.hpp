#pragma once
// Trajectory CSV: one row per waypoint, trajectories one after another.
//
//   trajectory,waypoint,q1,q2,...,qn        <- header: the joint names, or q1..qn when unnamed
//   0,0,0.1,-0.25,...                        <- trajectory 0, waypoint 0, joint positions
//   0,1,...
//   ...
//   0,H-1,...
//   1,0,...                                  <- trajectory 1 starts at waypoint 0
//
// Trajectories are numbered 0, 1, 2, ... in order and each has waypoints 0..H-1 in order, with one
// horizon H for all. Every line ends in '\n' (a trailing '\r' is accepted, as is a UTF-8 byte-order
// mark); fields are separated by ',' with no quoting and no spaces. Numbers are written as the
// shortest decimal that reads back to the same double (std::to_chars), so a float64 round trip is
// exact bit for bit; they are read with std::from_chars. Reading fails with a dse::ParseError
// naming the source, line and column for a wrong header, a wrong field count, an empty line, a
// field that is not a number, NaN or Inf, indices out of order, trajectories of different
// horizons, and a truncated file (a last line without '\n', or a trajectory cut short).
//
// Functions are reentrant.

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <string>
#include <string_view>
#include <system_error>
#include <unordered_set>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "dse/batch.hpp"
#include "dse/error.hpp"
#include "dse/io/atomic_file.hpp"
#include "dse/io/csv_field.hpp"
#include "dse/io/read_file.hpp"

namespace dse {

struct TrajectoryCsv {
  Batch<double> trajectories;            // count x (horizon * dof), waypoint-major rows (dse/batch.hpp)
  Index horizon = 0;                     // waypoints per trajectory
  std::vector<std::string> joint_names;  // dof names from the header; empty when it reads q1..qn

  [[nodiscard]] Index count() const { return trajectories.rows(); }
  [[nodiscard]] Index dof() const { return horizon == 0 ? 0 : trajectories.cols() / horizon; }
};

namespace detail {

// Appended, not "q" + std::to_string(...), which GCC 12 warns about falsely (docs/design.md,
// Decisions: "A warning-free build").
[[nodiscard]] inline std::string defaultJointName(Index j) {
  std::string name(1, 'q');
  name += std::to_string(j + 1);
  return name;
}

// The next field of `line` from `pos`: [pos, next ',' or end).
[[nodiscard]] inline std::string_view nextCsvField(std::string_view line, std::size_t& pos) {
  const std::size_t end = std::min(line.find(',', pos), line.size());
  const std::string_view field = line.substr(pos, end - pos);
  pos = end + 1;
  return field;
}

[[nodiscard]] inline std::size_t csvFieldCount(std::string_view line) {
  return static_cast<std::size_t>(std::count(line.begin(), line.end(), ',')) + 1;
}

// Trajectory CSV text as lines, read one at a time, and the ParseError of a line. The constructor
// drops a UTF-8 byte-order mark and rejects an empty text or one whose last line has no '\n'.
class CsvLines {
 public:
  CsvLines(std::string_view text, std::string_view source) : text_(text), source_(source) {
    if (text_.substr(0, 3) == "\xEF\xBB\xBF") text_.remove_prefix(3);
    if (text_.empty()) fail(1, "the file is empty, expected the header 'trajectory,waypoint,q1,...'");
    if (text_.back() != '\n') {
      fail(static_cast<std::size_t>(std::count(text_.begin(), text_.end(), '\n')) + 1,
           "truncated: the last line does not end with a newline");
    }
  }

  template <class... What>
  [[noreturn]] void fail(std::size_t line, const What&... what) const {
    throw ParseError(formatMessage(source_, ": line ", line, ": ", what...));
  }
  // As fail, for the line last read.
  template <class... What>
  [[noreturn]] void failHere(const What&... what) const {
    fail(line_number_, what...);
  }

  // The next line, without its '\n' and a '\r' before it.
  std::string_view next() {
    const std::size_t end = text_.find('\n', pos_);
    std::string_view line = text_.substr(pos_, end - pos_);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    pos_ = end + 1;
    ++line_number_;
    return line;
  }
  // The text after the lines read, every line of it ending in '\n'.
  [[nodiscard]] std::string_view rest() const { return text_.substr(pos_); }

 private:
  std::string_view text_, source_;
  std::size_t pos_ = 0, line_number_ = 0;
};

struct CsvHeader {
  Index dof = 0;
  std::vector<std::string> joint_names;  // empty when they read q1..qn
};

// The header, the first line: 'trajectory,waypoint,' and the joint names, each valid and distinct.
inline CsvHeader readCsvHeader(CsvLines& lines) {
  const std::string_view header = lines.next();
  std::size_t at = 0;
  if (nextCsvField(header, at) != "trajectory" || at > header.size() || nextCsvField(header, at) != "waypoint" ||
      at > header.size())
    lines.fail(1, "the header must start with 'trajectory,waypoint,' and name the joints; got '", header, "'");
  std::unordered_set<std::string_view> seen;
  bool default_names = true;
  std::vector<std::string> names;
  while (at <= header.size()) {
    const std::string_view name = nextCsvField(header, at);
    const std::size_t column = names.size() + 3;
    if (const char* problem = csvNameProblem(name))
      lines.fail(1, "column ", column, ": joint name '", name, "' ", problem);
    if (!seen.insert(name).second) lines.fail(1, "column ", column, ": joint name '", name, "' appears twice");
    default_names = default_names && name == defaultJointName(static_cast<Index>(names.size()));
    names.emplace_back(name);
  }
  CsvHeader out;
  out.dof = static_cast<Index>(names.size());
  if (!default_names) out.joint_names = std::move(names);
  return out;
}

// The name of column `column` (from 1) in messages.
inline std::string csvColumnName(std::size_t column, const std::vector<std::string>& joint_names) {
  return column == 1           ? std::string("trajectory")
         : column == 2         ? std::string("waypoint")
         : joint_names.empty() ? defaultJointName(static_cast<Index>(column) - 3)
                               : joint_names[column - 3];
}

// A trajectory or waypoint index of the line last read.
inline Index readCsvIndex(const CsvLines& lines, std::string_view field, std::size_t column,
                          const std::vector<std::string>& joint_names) {
  long long value = 0;
  const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), value);
  if (ec != std::errc() || end != field.data() + field.size() || value < 0)
    lines.failHere("column ", column, " (", csvColumnName(column, joint_names), "): '", field,
                   "' is not a non-negative integer");
  return static_cast<Index>(value);
}

// A joint position of the line last read: a finite double.
inline double readCsvJointValue(const CsvLines& lines, std::string_view field, std::size_t column,
                                const std::vector<std::string>& joint_names) {
  double x = 0.0;
  const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), x);
  if (ec == std::errc::result_out_of_range)
    lines.failHere("column ", column, " (", csvColumnName(column, joint_names), "): '", field,
                   "' is out of the range of a double");
  if (ec != std::errc() || end != field.data() + field.size() || field.empty())
    lines.failHere("column ", column, " (", csvColumnName(column, joint_names), "): '", field, "' is not a number");
  if (!std::isfinite(x))
    lines.failHere("column ", column, " (", csvColumnName(column, joint_names), "): '", field,
                   "' is not finite (NaN or Inf)");
  return x;
}

// The order of the rows: trajectories 0, 1, ... each with waypoints 0 .. H-1 in order, the first
// trajectory fixing the horizon H of all.
struct CsvRowOrder {
  Index horizon = 0, trajectory = 0, waypoint = -1;

  // Row r (from 0), the line last read, holds waypoint k of trajectory t.
  void accept(const CsvLines& lines, Index r, Index t, Index k) {
    if (r == 0) {
      if (t != 0) lines.failHere("column 1 (trajectory): the first row must be trajectory 0, got ", t);
      if (k != 0) lines.failHere("column 2 (waypoint): trajectory 0 must start at waypoint 0, got ", k);
    } else if (t == trajectory) {
      if (k != waypoint + 1)
        lines.failHere("column 2 (waypoint): waypoint ", k, " of trajectory ", t, " is out of order, expected ",
                       waypoint + 1);
      if (horizon > 0 && k >= horizon)
        lines.failHere("column 2 (waypoint): trajectory ", t, " has more than the ", horizon,
                       " waypoints of trajectory 0; all trajectories need one horizon");
    } else if (t == trajectory + 1) {
      if (k != 0) lines.failHere("column 2 (waypoint): trajectory ", t, " must start at waypoint 0, got ", k);
      // The previous trajectory is complete; the first one fixes the horizon.
      if (horizon == 0)
        horizon = waypoint + 1;
      else if (waypoint + 1 != horizon)
        lines.failHere("trajectory ", trajectory, " ended after ", waypoint + 1, " waypoints, trajectory 0 has ",
                       horizon, "; all trajectories need one horizon");
      trajectory = t;
    } else {
      lines.failHere("column 1 (trajectory): trajectory ", t, " is out of order after trajectory ", trajectory,
                     ", expected ", trajectory, " or ", trajectory + 1);
    }
    waypoint = k;
  }

  // After the last row, the line last read: the last trajectory must be complete.
  void finish(const CsvLines& lines) {
    if (horizon == 0)
      horizon = waypoint + 1;
    else if (waypoint + 1 != horizon)
      lines.failHere("truncated: the last trajectory (", trajectory, ") has ", waypoint + 1, " of ", horizon,
                     " waypoints");
  }
};

}  // namespace detail

// Parses trajectory CSV text; `source` names it in messages (usually the path).
[[nodiscard]] inline TrajectoryCsv parseTrajectoryCsv(std::string_view text, std::string_view source = "<memory>") {
  detail::CsvLines lines(text, source);
  detail::CsvHeader header = detail::readCsvHeader(lines);
  const Index dof = header.dof;
  TrajectoryCsv table;
  table.joint_names = std::move(header.joint_names);
  const std::size_t fields = static_cast<std::size_t>(dof) + 2;

  // One row per remaining line. The values grow as rows are read: reserving rows x dof up front
  // would let a wide header over many empty lines ask for a quadratic allocation, while every value
  // read has consumed at least two bytes ("0,"), so the values never need more than bytes / 2.
  const std::string_view rest = lines.rest();
  const auto rows = static_cast<Index>(std::count(rest.begin(), rest.end(), '\n'));
  if (rows == 0) lines.fail(2, "no waypoints after the header");
  std::vector<double> values;
  values.reserve(std::min(static_cast<std::size_t>(rows), rest.size() / 2 / static_cast<std::size_t>(dof)) *
                 static_cast<std::size_t>(dof));
  detail::CsvRowOrder order;
  for (Index r = 0; r < rows; ++r) {
    const std::string_view line = lines.next();
    if (line.empty()) lines.failHere("empty line");
    if (const std::size_t n = detail::csvFieldCount(line); n != fields)
      lines.failHere("expected ", fields, " fields (trajectory, waypoint and ", dof, " joints), got ", n);
    std::size_t at = 0;
    const Index t = detail::readCsvIndex(lines, detail::nextCsvField(line, at), 1, table.joint_names);
    const Index k = detail::readCsvIndex(lines, detail::nextCsvField(line, at), 2, table.joint_names);
    order.accept(lines, r, t, k);
    for (Index j = 0; j < dof; ++j)
      values.push_back(detail::readCsvJointValue(lines, detail::nextCsvField(line, at), static_cast<std::size_t>(j) + 3,
                                                 table.joint_names));
  }
  order.finish(lines);

  table.horizon = order.horizon;
  table.trajectories = Eigen::Map<const Batch<double>>(values.data(), order.trajectory + 1, order.horizon * dof);
  return table;
}

// The CSV text of `trajectories` (count x (horizon * dof), waypoint-major). `joint_names` is empty
// (the header reads q1..qn) or holds dof names without commas, quotes or control characters.
// Throws DimensionMismatch for sizes that do not fit, InvalidArgument for a bad name, an empty
// batch or a non-finite value (which could not be read back).
[[nodiscard]] inline std::string formatTrajectoryCsv(ConstBatchRef<double> trajectories, Index horizon,
                                                     const std::vector<std::string>& joint_names = {}) {
  if (horizon < 1 || trajectories.cols() % horizon != 0 || trajectories.cols() == 0)
    throw DimensionMismatch(formatMessage("formatTrajectoryCsv: ", trajectories.cols(), " columns do not split into ",
                                          horizon, " waypoints of >= 1 joint"));
  if (trajectories.rows() == 0) throw InvalidArgument("formatTrajectoryCsv: no trajectories to write");
  const Index dof = trajectories.cols() / horizon;
  if (!joint_names.empty() && static_cast<Index>(joint_names.size()) != dof)
    throw DimensionMismatch(
        formatMessage("formatTrajectoryCsv: ", joint_names.size(), " joint names for ", dof, " joints"));
  std::string out = "trajectory,waypoint";
  std::unordered_set<std::string_view> seen;
  for (Index j = 0; j < dof; ++j) {
    const std::string name =
        joint_names.empty() ? detail::defaultJointName(j) : joint_names[static_cast<std::size_t>(j)];
    if (const char* problem = detail::csvNameProblem(name))
      throw InvalidArgument(formatMessage("formatTrajectoryCsv: joint name '", name, "' ", problem));
    if (!joint_names.empty() && !seen.insert(joint_names[static_cast<std::size_t>(j)]).second)
      throw InvalidArgument(formatMessage("formatTrajectoryCsv: joint name '", name, "' appears twice"));
    out += ',' + name;
  }
  out += '\n';
  out.reserve(out.size() + static_cast<std::size_t>(trajectories.size()) * 24);
  char buffer[64];
  const auto append = [&](auto value) {
    const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, value);
    out.append(buffer, end);
  };
  for (Index t = 0; t < trajectories.rows(); ++t)
    for (Index k = 0; k < horizon; ++k) {
      append(t);
      out += ',';
      append(k);
      for (Index j = 0; j < dof; ++j) {
        const double x = trajectories(t, k * dof + j);
        if (!std::isfinite(x))
          throw InvalidArgument(formatMessage("formatTrajectoryCsv: trajectory ", t, " waypoint ", k, " joint ", j,
                                              " is ", x, ", not finite"));
        out += ',';
        append(x);
      }
      out += '\n';
    }
  return out;
}

// Reads a trajectory CSV file: IoError if it cannot be read, ParseError (naming it) if malformed.
[[nodiscard]] inline TrajectoryCsv readTrajectoryCsv(const std::filesystem::path& path) {
  return parseTrajectoryCsv(readFile(path), path.string());
}

// Writes trajectory CSV atomically (dse/io/atomic_file.hpp); errors as formatTrajectoryCsv, and
// IoError if the file cannot be written.
inline void writeTrajectoryCsv(const std::filesystem::path& path, ConstBatchRef<double> trajectories, Index horizon,
                               const std::vector<std::string>& joint_names = {}) {
  writeFileAtomically(path, formatTrajectoryCsv(trajectories, horizon, joint_names));
}

}  // namespace dse
