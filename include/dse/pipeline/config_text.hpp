#pragma once
// ConfigText: the canonical text of a configuration and its fingerprint, the key under which a
// trained model is cached (dse/pipeline/model_cache.hpp).
//
// One "key = value" line per field, in the order added; doubles are printed with 17 significant
// digits so the text determines every value bit for bit; vectors as space-separated lists. The
// fingerprint is 64-bit FNV-1a of the text. Two configurations with equal text are the same
// configuration; a cache also compares the whole text, so a fingerprint collision cannot return
// the wrong model.
//
// Keys are non-empty and contain neither '=' nor a line break; values contain no line break
// (InvalidArgument otherwise).

#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>
#include <type_traits>

#include <Eigen/Core>

#include "dse/error.hpp"

namespace dse {

class ConfigText {
 public:
  ConfigText& add(std::string_view key, std::string_view value) {
    if (key.empty() || key.find_first_of("=\n\r") != std::string_view::npos)
      throw InvalidArgument(formatMessage("ConfigText: key '", key, "' is empty or contains '=' or a line break"));
    if (value.find_first_of("\n\r") != std::string_view::npos)
      throw InvalidArgument(formatMessage("ConfigText: the value of '", key, "' contains a line break"));
    text_.append(key).append(" = ").append(value).append("\n");
    return *this;
  }
  ConfigText& add(std::string_view key, const char* value) { return add(key, std::string_view(value)); }
  ConfigText& add(std::string_view key, const std::string& value) { return add(key, std::string_view(value)); }
  ConfigText& add(std::string_view key, bool value) { return add(key, value ? "true" : "false"); }
  template <class T>
  requires(std::is_integral_v<T> && !std::is_same_v<T, bool>) ConfigText& add(std::string_view key, T value) {
    return add(key, std::to_string(value));
  }
  ConfigText& add(std::string_view key, double value) { return add(key, number(value)); }
  ConfigText& add(std::string_view key, const Eigen::VectorXd& values) {
    std::string out;
    for (Eigen::Index i = 0; i < values.size(); ++i) {
      if (i > 0) out += ' ';
      out += number(values[i]);
    }
    return add(key, out);
  }
  // Every line of `other`, its key prefixed by "prefix.".
  ConfigText& add(std::string_view prefix, const ConfigText& other) {
    std::string_view rest = other.text_;
    while (!rest.empty()) {
      const std::size_t end = rest.find('\n');
      text_.append(prefix).append(".").append(rest.substr(0, end + 1));
      rest.remove_prefix(end + 1);
    }
    return *this;
  }

  [[nodiscard]] const std::string& text() const { return text_; }

  [[nodiscard]] std::uint64_t fingerprint() const {
    std::uint64_t h = 0xcbf29ce484222325ull;
    for (const char c : text_) h = (h ^ static_cast<unsigned char>(c)) * 0x100000001b3ull;
    return h;
  }
  // The fingerprint as 16 lower-case hex digits.
  [[nodiscard]] std::string fingerprintHex() const {
    char out[17];
    std::snprintf(out, sizeof out, "%016llx", static_cast<unsigned long long>(fingerprint()));
    return out;
  }

  friend bool operator==(const ConfigText& a, const ConfigText& b) { return a.text_ == b.text_; }

 private:
  static std::string number(double v) {
    char out[32];
    std::snprintf(out, sizeof out, "%.17g", v);
    return out;
  }

  std::string text_;
};

}  // namespace dse
