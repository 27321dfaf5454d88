// Result<T>: a value or an Error, for failures a caller is expected to handle
// (bad file, malformed message, too few points). Shaped like std::expected,
// which g++ 12 only offers under -std=c++2b.
#pragma once

#include <string>
#include <utility>
#include <variant>

#include "core/check.h"

namespace station::core {

// What kind of failure an Error is, so that an edge (the REST layer, a CLI)
// can answer it without parsing the message: one function in server/net maps
// these to HTTP statuses.
enum class ErrorCode {
  kInvalidArgument,  // the input is wrong: a bad file, message or option
  kNotFound,         // what was asked for does not exist
  kConflict,         // the request clashes with the current state
  kUnavailable,      // cannot be done now (not ready, busy); may succeed later
  kUnauthenticated,  // missing or bad credentials
  kInternal,         // a fault of ours (a database write failed)
};

// A human-readable reason, written to be shown to a user as one line, and
// its kind.
struct Error {
  std::string message;
  // Fail(message) is the common case, a bad input. A failure of our own
  // (database, disk) must say so with Internal(), or the REST layer answers
  // 400 where it means 500.
  ErrorCode code = ErrorCode::kInvalidArgument;
};

// Makes an Error; `Result<T> r = Fail("...")` converts implicitly.
inline Error Fail(std::string message) { return Error{std::move(message)}; }
inline Error Fail(ErrorCode code, std::string message) { return Error{std::move(message), code}; }
inline Error NotFound(std::string message) {
  return Fail(ErrorCode::kNotFound, std::move(message));
}
inline Error Conflict(std::string message) {
  return Fail(ErrorCode::kConflict, std::move(message));
}
inline Error Unavailable(std::string message) {
  return Fail(ErrorCode::kUnavailable, std::move(message));
}
inline Error Unauthenticated(std::string message) {
  return Fail(ErrorCode::kUnauthenticated, std::move(message));
}
inline Error Internal(std::string message) {
  return Fail(ErrorCode::kInternal, std::move(message));
}

template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : data_(std::move(value)) {}      // NOLINT: implicit by design
  Result(Error error) : data_(std::move(error)) {}  // NOLINT: implicit by design

  bool ok() const { return std::holds_alternative<T>(data_); }
  explicit operator bool() const { return ok(); }

  // Precondition: ok(). Calling these on an error is a bug (throws).
  const T& value() const& {
    STATION_CHECK(ok(), "Result::value() on error: " + std::get<Error>(data_).message);
    return std::get<T>(data_);
  }
  T& value() & {
    STATION_CHECK(ok(), "Result::value() on error: " + std::get<Error>(data_).message);
    return std::get<T>(data_);
  }
  T&& value() && {
    STATION_CHECK(ok(), "Result::value() on error: " + std::get<Error>(data_).message);
    return std::get<T>(std::move(data_));
  }
  const T& operator*() const& { return value(); }
  T& operator*() & { return value(); }
  const T* operator->() const { return &value(); }
  T* operator->() { return &value(); }

  // Precondition: !ok().
  const Error& error() const {
    STATION_CHECK(!ok(), "Result::error() on a value");
    return std::get<Error>(data_);
  }

 private:
  std::variant<T, Error> data_;
};

// Result of an operation that yields nothing but may fail.
struct Ok {};
using Status = Result<Ok>;
inline Status OkStatus() { return Ok{}; }

}  // namespace station::core

// Returns the error of a failed Result from the enclosing function.
#define STATION_RETURN_IF_ERROR(expr)                          \
  do {                                                         \
    auto station_status_ = (expr);                             \
    if (!station_status_.ok()) return station_status_.error(); \
  } while (false)
