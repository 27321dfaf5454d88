// The SessionStore contract as a value-parameterised test suite: every test
// runs against each store (SQLite in sessions_test, PostgreSQL in
// sessions_pg_test), so the two keep one meaning.
#pragma once

#include <gtest/gtest.h>

#include <functional>
#include <memory>
#include <ostream>
#include <string>

#include "core/result.h"
#include "server/sessions/session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions::testing {

struct StoreBackend {
  std::string name;  // "sqlite", "postgresql": the test name suffix
  // A new empty database for one test (a file in `dir`, or a URL).
  std::function<core::Result<std::string>(const std::filesystem::path& dir)> fresh;
  // Opens the store at `where` as station `station`.
  std::function<core::Result<std::unique_ptr<SessionStore>>(const std::string& where,
                                                            const std::string& station)>
      open;
  // Why the backend cannot run here ("" when it can): the tests skip, loudly.
  std::function<std::string()> unavailable = [] { return std::string(); };
};

class SessionStoreContract : public ::testing::TestWithParam<StoreBackend> {
 protected:
  void SetUp() override;
  // The test's database opened as `station` (a second call: another
  // station's connection to the same database).
  std::unique_ptr<SessionStore> Open(const std::string& station = "bay-1");
  const std::string& where() const { return where_; }

 private:
  TempDir dir_;
  std::string where_;
};

std::string BackendName(const ::testing::TestParamInfo<StoreBackend>& info);
// gtest (and so ctest's test list) shows the backend by its name.
inline void PrintTo(const StoreBackend& backend, std::ostream* os) { *os << backend.name; }

// A visible sample with a recognisable pose.
Sample MakeSample(int64_t t_us, double x);
// A store with instructor "ann" and one started session; returns its id.
int64_t StartedSession(SessionStore& store, const std::string& trainee = "Bob");

}  // namespace station::server::sessions::testing
