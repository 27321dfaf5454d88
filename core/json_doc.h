// JSON documents that remember the line of every field, so that validation
// errors can say "calibration.json:12: cameras[0].K: expected a 3x3 matrix".
#pragma once

#include <Eigen/Core>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "core/result.h"

namespace station::core {

using Json = nlohmann::json;

struct JsonDoc {
  Json root;
  std::string source;                      // shown in errors, e.g. a file name
  std::map<std::string, int> field_lines;  // JSON pointer -> 1-based line

  // Line of the field at `pointer`, or of its nearest ancestor; 0 if unknown.
  int LineOf(const std::string& pointer) const;
};

// Parses `text`; a syntax error reads "SOURCE:LINE:COL: malformed JSON: ...".
// `max_depth` bounds nesting (untrusted input).
Result<JsonDoc> ParseJsonDoc(std::string_view text, std::string source, int max_depth = 64);

// Thrown by FieldReader inside a decoder; DecodeJson turns it into an Error.
struct FieldError {
  std::string message;
};

// Typed access to the fields of a JsonDoc with errors that name the field
// (as cameras[0].K) and its line. Nodes are addressed by JSON pointer.
class FieldReader {
 public:
  explicit FieldReader(const JsonDoc& doc) : doc_(doc) {}

  const Json& Root() const { return doc_.root; }
  bool Has(const Json& object, const std::string& key) const {
    return object.is_object() && object.contains(key);
  }
  const Json& Object(const Json& parent, const std::string& parent_ptr,
                     const std::string& key) const;
  const Json& Array(const Json& parent, const std::string& parent_ptr,
                    const std::string& key) const;
  double Number(const Json& parent, const std::string& parent_ptr, const std::string& key) const;
  double NumberOr(const Json& parent, const std::string& parent_ptr, const std::string& key,
                  double fallback) const;
  int64_t Integer(const Json& parent, const std::string& parent_ptr, const std::string& key) const;
  std::string String(const Json& parent, const std::string& parent_ptr,
                     const std::string& key) const;
  Eigen::Vector3d Vector3(const Json& parent, const std::string& parent_ptr,
                          const std::string& key) const;
  Eigen::Matrix3d Matrix3(const Json& parent, const std::string& parent_ptr,
                          const std::string& key) const;
  Eigen::Matrix<double, 3, 4> Matrix34(const Json& parent, const std::string& parent_ptr,
                                       const std::string& key) const;
  Eigen::MatrixXd Matrix(const Json& parent, const std::string& parent_ptr, const std::string& key,
                         int rows, int cols) const;

  // Throws FieldError "SOURCE:LINE: FIELD: what".
  [[noreturn]] void Fail(const std::string& pointer, const std::string& what) const;

 private:
  const Json& Field(const Json& parent, const std::string& parent_ptr,
                    const std::string& key) const;
  const JsonDoc& doc_;
};

// "/cameras/0/K" -> "cameras[0].K".
std::string ReadablePath(const std::string& pointer);

// Runs `decode(reader)` and converts a FieldError into an Error.
template <typename T, typename F>
Result<T> DecodeJson(const JsonDoc& doc, F&& decode) {
  try {
    FieldReader reader(doc);
    return decode(reader);
  } catch (const FieldError& e) {
    return Error{e.message};
  }
}

// Indented JSON for files people read: arrays of numbers (and arrays of
// such arrays, i.e. matrices) stay on one line, like [[1, 0, 0], [0, 1, 0]].
std::string DumpReadable(const Json& value);

// Eigen <-> JSON helpers (row-major nested arrays).
Json ToJson(const Eigen::Vector3d& v);
Json ToJson(const Eigen::Vector2d& v);
Json ToJson(const Eigen::MatrixXd& m);

}  // namespace station::core
