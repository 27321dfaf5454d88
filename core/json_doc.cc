// Line-tracking JSON parsing (nlohmann SAX + a newline-counting iterator).
#include "core/json_doc.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <vector>

namespace station::core {
namespace {

// Input iterator over the text that counts newlines as the lexer reads, so
// SAX events know their line.
class CountingIterator {
 public:
  using iterator_category = std::input_iterator_tag;
  using value_type = char;
  using difference_type = std::ptrdiff_t;
  using pointer = const char*;
  using reference = const char&;

  CountingIterator(const char* p, int* line) : p_(p), line_(line) {}
  reference operator*() const { return *p_; }
  CountingIterator& operator++() {
    if (*p_ == '\n') ++*line_;
    ++p_;
    return *this;
  }
  CountingIterator operator++(int) {
    CountingIterator old = *this;
    ++*this;
    return old;
  }
  bool operator==(const CountingIterator& o) const { return p_ == o.p_; }
  bool operator!=(const CountingIterator& o) const { return p_ != o.p_; }

 private:
  const char* p_;
  int* line_;
};

// Builds the DOM (via nlohmann's own DOM SAX parser) and records the line of
// every object member and array element.
class LineRecordingSax {
 public:
  LineRecordingSax(Json& root, std::map<std::string, int>& lines, const int& line, int max_depth)
      : dom_(root, /*allow_exceptions=*/false), lines_(lines), line_(line), max_depth_(max_depth) {}

  bool null() { return Element() && dom_.null(); }
  bool boolean(bool v) { return Element() && dom_.boolean(v); }
  bool number_integer(Json::number_integer_t v) { return Element() && dom_.number_integer(v); }
  bool number_unsigned(Json::number_unsigned_t v) { return Element() && dom_.number_unsigned(v); }
  bool number_float(Json::number_float_t v, const std::string& s) {
    return Element() && dom_.number_float(v, s);
  }
  bool string(std::string& v) { return Element() && dom_.string(v); }
  bool binary(Json::binary_t& v) { return Element() && dom_.binary(v); }
  bool start_object(std::size_t n) { return Push(false) && dom_.start_object(n); }
  bool end_object() {
    stack_.pop_back();
    return dom_.end_object();
  }
  bool start_array(std::size_t n) { return Push(true) && dom_.start_array(n); }
  bool end_array() {
    stack_.pop_back();
    return dom_.end_array();
  }
  bool key(std::string& k) {
    Frame& top = stack_.back();
    top.key = k;
    lines_[top.pointer + "/" + Escape(k)] = line_;
    return dom_.key(k);
  }
  bool parse_error(std::size_t pos, const std::string& token,
                   const nlohmann::detail::exception& e) {
    error_position_ = pos;
    error_ = e.what();
    (void)token;
    return false;
  }

  const std::string& error() const { return error_; }
  std::size_t error_position() const { return error_position_; }
  bool too_deep() const { return too_deep_; }

 private:
  struct Frame {
    bool array = false;
    std::size_t next_index = 0;
    std::string key;
    std::string pointer;
  };

  static std::string Escape(const std::string& k) {
    std::string out;
    for (char c : k) {
      if (c == '~')
        out += "~0";
      else if (c == '/')
        out += "~1";
      else
        out += c;
    }
    return out;
  }

  // The pointer of the value that starts now.
  std::string CurrentPointer() {
    if (stack_.empty()) return "";
    Frame& top = stack_.back();
    if (top.array) {
      std::string p = top.pointer + "/" + std::to_string(top.next_index++);
      lines_[p] = line_;
      return p;
    }
    return top.pointer + "/" + Escape(top.key);
  }
  bool Element() {
    CurrentPointer();
    return true;
  }
  bool Push(bool array) {
    if (static_cast<int>(stack_.size()) >= max_depth_) {
      too_deep_ = true;
      return false;
    }
    Frame f;
    f.array = array;
    f.pointer = CurrentPointer();
    if (stack_.empty()) lines_[""] = line_;
    stack_.push_back(std::move(f));
    return true;
  }

  nlohmann::detail::json_sax_dom_parser<Json> dom_;
  std::map<std::string, int>& lines_;
  const int& line_;
  int max_depth_;
  std::vector<Frame> stack_;
  std::string error_;
  std::size_t error_position_ = 0;
  bool too_deep_ = false;
};

std::pair<int, int> LineColumn(std::string_view text, std::size_t pos) {
  int line = 1, col = 1;
  for (std::size_t i = 0; i < pos && i < text.size(); ++i) {
    if (text[i] == '\n') {
      ++line;
      col = 1;
    } else {
      ++col;
    }
  }
  return {line, col};
}

}  // namespace

int JsonDoc::LineOf(const std::string& pointer) const {
  std::string p = pointer;
  while (true) {
    auto it = field_lines.find(p);
    if (it != field_lines.end()) return it->second;
    if (p.empty()) return 0;
    p = p.substr(0, p.rfind('/'));
  }
}

Result<JsonDoc> ParseJsonDoc(std::string_view text, std::string source, int max_depth) {
  JsonDoc doc;
  doc.source = std::move(source);
  int line = 1;
  LineRecordingSax sax(doc.root, doc.field_lines, line, max_depth);
  CountingIterator first(text.data(), &line), last(text.data() + text.size(), &line);
  const bool ok = Json::sax_parse(first, last, &sax, nlohmann::detail::input_format_t::json,
                                  /*strict=*/true, /*ignore_comments=*/false);
  if (sax.too_deep()) {
    return Fail(doc.source + ":" + std::to_string(line) + ": JSON nested deeper than " +
                std::to_string(max_depth) + " levels");
  }
  if (!ok) {
    auto [l, c] = LineColumn(text, sax.error_position() == 0 ? 0 : sax.error_position() - 1);
    std::string what = sax.error();
    // Drop nlohmann's "[json.exception.parse_error.101] parse error at line 1, column 2: " prefix.
    if (auto colon = what.find(": ", what.find("parse error")); colon != std::string::npos) {
      what = what.substr(colon + 2);
    }
    return Fail(doc.source + ":" + std::to_string(l) + ":" + std::to_string(c) +
                ": malformed JSON: " + what);
  }
  return doc;
}

std::string ReadablePath(const std::string& pointer) {
  std::string out;
  std::size_t i = 0;
  while (i < pointer.size()) {
    std::size_t next = pointer.find('/', i + 1);
    std::string token =
        pointer.substr(i + 1, next == std::string::npos ? std::string::npos : next - i - 1);
    const bool index = !token.empty() && token.find_first_not_of("0123456789") == std::string::npos;
    if (index) {
      out += "[" + token + "]";
    } else {
      out += (out.empty() ? "" : ".") + token;
    }
    if (next == std::string::npos) break;
    i = next;
  }
  return out.empty() ? "(top level)" : out;
}

void FieldReader::Fail(const std::string& pointer, const std::string& what) const {
  const int line = doc_.LineOf(pointer);
  throw FieldError{doc_.source + (line > 0 ? ":" + std::to_string(line) : "") + ": " +
                   ReadablePath(pointer) + ": " + what};
}

const Json& FieldReader::Field(const Json& parent, const std::string& parent_ptr,
                               const std::string& key) const {
  if (!parent.is_object()) Fail(parent_ptr, "expected an object");
  auto it = parent.find(key);
  if (it == parent.end()) Fail(parent_ptr + "/" + key, "missing required field");
  return *it;
}

const Json& FieldReader::Object(const Json& parent, const std::string& parent_ptr,
                                const std::string& key) const {
  const Json& v = Field(parent, parent_ptr, key);
  if (!v.is_object()) Fail(parent_ptr + "/" + key, "expected an object");
  return v;
}

const Json& FieldReader::Array(const Json& parent, const std::string& parent_ptr,
                               const std::string& key) const {
  const Json& v = Field(parent, parent_ptr, key);
  if (!v.is_array()) Fail(parent_ptr + "/" + key, "expected an array");
  return v;
}

double FieldReader::Number(const Json& parent, const std::string& parent_ptr,
                           const std::string& key) const {
  const Json& v = Field(parent, parent_ptr, key);
  if (!v.is_number()) Fail(parent_ptr + "/" + key, "expected a number");
  const double d = v.get<double>();
  if (!std::isfinite(d)) Fail(parent_ptr + "/" + key, "expected a finite number");
  return d;
}

double FieldReader::NumberOr(const Json& parent, const std::string& parent_ptr,
                             const std::string& key, double fallback) const {
  return Has(parent, key) ? Number(parent, parent_ptr, key) : fallback;
}

int64_t FieldReader::Integer(const Json& parent, const std::string& parent_ptr,
                             const std::string& key) const {
  const Json& v = Field(parent, parent_ptr, key);
  if (v.is_number_integer()) {
    if (v.is_number_unsigned() && v.get<uint64_t>() > static_cast<uint64_t>(INT64_MAX)) {
      Fail(parent_ptr + "/" + key, "integer out of range");
    }
    return v.get<int64_t>();
  }
  Fail(parent_ptr + "/" + key, "expected an integer");
}

std::string FieldReader::String(const Json& parent, const std::string& parent_ptr,
                                const std::string& key) const {
  const Json& v = Field(parent, parent_ptr, key);
  if (!v.is_string()) Fail(parent_ptr + "/" + key, "expected a string");
  return v.get<std::string>();
}

Eigen::MatrixXd FieldReader::Matrix(const Json& parent, const std::string& parent_ptr,
                                    const std::string& key, int rows, int cols) const {
  const Json& v = Field(parent, parent_ptr, key);
  const std::string ptr = parent_ptr + "/" + key;
  const std::string shape = rows == 1 ? "an array of " + std::to_string(cols) + " numbers"
                                      : "a " + std::to_string(rows) + "x" + std::to_string(cols) +
                                            " matrix (nested arrays of numbers)";
  Eigen::MatrixXd m(rows, cols);
  if (rows == 1) {
    if (!v.is_array() || v.size() != static_cast<size_t>(cols)) Fail(ptr, "expected " + shape);
    for (int c = 0; c < cols; ++c) {
      if (!v[static_cast<size_t>(c)].is_number())
        Fail(ptr + "/" + std::to_string(c), "expected " + shape);
      m(0, c) = v[static_cast<size_t>(c)].get<double>();
    }
  } else {
    if (!v.is_array() || v.size() != static_cast<size_t>(rows)) Fail(ptr, "expected " + shape);
    for (int r = 0; r < rows; ++r) {
      const Json& row = v[static_cast<size_t>(r)];
      const std::string rptr = ptr + "/" + std::to_string(r);
      if (!row.is_array() || row.size() != static_cast<size_t>(cols))
        Fail(rptr, "expected " + shape);
      for (int c = 0; c < cols; ++c) {
        if (!row[static_cast<size_t>(c)].is_number()) Fail(rptr, "expected " + shape);
        m(r, c) = row[static_cast<size_t>(c)].get<double>();
      }
    }
  }
  if (!m.allFinite()) Fail(ptr, "expected finite numbers");
  return m;
}

Eigen::Vector3d FieldReader::Vector3(const Json& parent, const std::string& parent_ptr,
                                     const std::string& key) const {
  return Matrix(parent, parent_ptr, key, 1, 3).transpose();
}

Eigen::Matrix3d FieldReader::Matrix3(const Json& parent, const std::string& parent_ptr,
                                     const std::string& key) const {
  return Matrix(parent, parent_ptr, key, 3, 3);
}

Eigen::Matrix<double, 3, 4> FieldReader::Matrix34(const Json& parent, const std::string& parent_ptr,
                                                  const std::string& key) const {
  return Matrix(parent, parent_ptr, key, 3, 4);
}

namespace {

bool IsCompact(const Json& v) {
  if (!v.is_array()) return false;
  for (const auto& e : v) {
    if (e.is_object()) return false;
    if (e.is_array() &&
        !std::all_of(e.begin(), e.end(), [](const Json& x) { return x.is_primitive(); })) {
      return false;
    }
  }
  return true;
}

std::string CompactArray(const Json& v) {
  std::string out = "[";
  for (size_t i = 0; i < v.size(); ++i) {
    if (i) out += ", ";
    out += v[i].is_array() ? CompactArray(v[i]) : v[i].dump();
  }
  return out + "]";
}

void DumpInto(const Json& v, int indent, std::string& out) {
  const std::string pad(static_cast<size_t>(indent) * 2, ' '),
      inner(static_cast<size_t>(indent + 1) * 2, ' ');
  if (v.is_object() && !v.empty()) {
    out += "{\n";
    size_t i = 0;
    for (auto it = v.begin(); it != v.end(); ++it, ++i) {
      out += inner + Json(it.key()).dump() + ": ";
      DumpInto(it.value(), indent + 1, out);
      out += i + 1 < v.size() ? ",\n" : "\n";
    }
    out += pad + "}";
  } else if (v.is_array() && !v.empty() && !IsCompact(v)) {
    out += "[\n";
    for (size_t i = 0; i < v.size(); ++i) {
      out += inner;
      DumpInto(v[i], indent + 1, out);
      out += i + 1 < v.size() ? ",\n" : "\n";
    }
    out += pad + "]";
  } else if (v.is_array()) {
    out += CompactArray(v);
  } else {
    out += v.dump();
  }
}

}  // namespace

std::string DumpReadable(const Json& value) {
  std::string out;
  DumpInto(value, 0, out);
  return out + "\n";
}

Json ToJson(const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); }
Json ToJson(const Eigen::Vector2d& v) { return Json::array({v.x(), v.y()}); }
Json ToJson(const Eigen::MatrixXd& m) {
  Json rows = Json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    Json row = Json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}

}  // namespace station::core
