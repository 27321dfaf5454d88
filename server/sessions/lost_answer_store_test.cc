// The recorder against a store whose commits go through but whose answers
// are lost (the connection broke between COMMIT and its reply): the
// recorder sends the batch again, and the sample and event numbers keep it
// from being stored twice.
#include <gtest/gtest.h>

#include <atomic>

#include "server/sessions/sample_recorder.h"
#include "server/sessions/sqlite_session_store.h"
#include "server/sessions/test_util.h"

namespace station::server::sessions {
namespace {

// Forwards to a real store; every `fail_every`-th Append is committed and
// then reported as a broken connection.
class LostAnswerStore final : public SessionStore {
 public:
  LostAnswerStore(SessionStore& real, int fail_every) : real_(real), fail_every_(fail_every) {}
  std::atomic<int> lost_answers{0};

  core::Status Append(int64_t session_id, std::span<const Sample> samples,
                      std::span<const Event> events) override {
    STATION_RETURN_IF_ERROR(real_.Append(session_id, samples, events));
    if (++appends_ % fail_every_ != 0) return core::OkStatus();
    ++lost_answers;
    return core::Unavailable("server closed the connection unexpectedly");
  }

  using SessionStore::AddInstructor;
  using SessionStore::ListSessions;
  core::Result<int64_t> AddInstructor(const std::string& n, const std::string& h, int64_t c,
                                      bool a) override {
    return real_.AddInstructor(n, h, c, a);
  }
  core::Result<std::optional<Instructor>> FindInstructor(const std::string& n) override {
    return real_.FindInstructor(n);
  }
  core::Result<std::optional<Instructor>> FindInstructorById(int64_t id) override {
    return real_.FindInstructorById(id);
  }
  core::Status UpdatePasswordHash(int64_t id, const std::string& h) override {
    return real_.UpdatePasswordHash(id, h);
  }
  core::Result<std::vector<Instructor>> ListInstructors() override {
    return real_.ListInstructors();
  }
  core::Status RemoveInstructor(int64_t id, int64_t t) override {
    return real_.RemoveInstructor(id, t);
  }
  core::Result<std::vector<Trainee>> ListTrainees() override { return real_.ListTrainees(); }
  core::Status RenameTrainee(int64_t id, const std::string& n) override {
    return real_.RenameTrainee(id, n);
  }
  core::Result<int64_t> MergeTrainees(int64_t a, int64_t b) override {
    return real_.MergeTrainees(a, b);
  }
  core::Status AddToken(const TokenRecord& t) override { return real_.AddToken(t); }
  core::Result<std::optional<TokenRecord>> FindToken(const std::string& h) override {
    return real_.FindToken(h);
  }
  core::Status DeleteExpiredTokens(int64_t t) override { return real_.DeleteExpiredTokens(t); }
  core::Status DeleteToken(const std::string& h) override { return real_.DeleteToken(h); }
  core::Status DeleteTokensOf(int64_t id) override { return real_.DeleteTokensOf(id); }
  core::Result<int64_t> CreateSession(const std::string& tr, const std::string& ta, SessionMode m,
                                      int64_t i, int64_t c) override {
    return real_.CreateSession(tr, ta, m, i, c);
  }
  core::Result<std::optional<SessionRecord>> GetSession(int64_t id) override {
    return real_.GetSession(id);
  }
  core::Result<std::vector<SessionRecord>> ListSessions(const SessionFilter& f) override {
    return real_.ListSessions(f);
  }
  core::Status MarkStarted(int64_t id, int64_t t, const std::string& c, const std::string& r,
                           const std::string& v) override {
    return real_.MarkStarted(id, t, c, r, v);
  }
  core::Status SetTargetViews(int64_t id, const std::string& j) override {
    return real_.SetTargetViews(id, j);
  }
  core::Status MarkStopped(int64_t id, int64_t t, const std::string& m) override {
    return real_.MarkStopped(id, t, m);
  }
  core::Result<std::vector<Sample>> LoadSamples(int64_t id) override {
    return real_.LoadSamples(id);
  }
  core::Result<std::vector<Event>> LoadEvents(int64_t id) override { return real_.LoadEvents(id); }
  core::Status AddSamplesLost(int64_t id, int64_t n) override {
    return real_.AddSamplesLost(id, n);
  }
  core::Result<int64_t> PurgeSamples(int64_t b, int64_t n) override {
    return real_.PurgeSamples(b, n);
  }
  const std::string& station_name() const override { return real_.station_name(); }
  std::string Describe() const override { return real_.Describe(); }

 private:
  SessionStore& real_;
  const int fail_every_;
  std::atomic<int> appends_{0};
};

TEST(SampleRecorder, BatchRetriedAfterALostCommitAnswerIsStoredOnce) {
  testing::TempDir dir;
  auto real = std::move(SqliteSessionStore::Open(dir / "s.db")).value();
  const int64_t ann = real->AddInstructor("ann", "h", 1).value();
  const int64_t id = real->CreateSession("Bob", "", SessionMode::kLive, ann, 1).value();
  ASSERT_TRUE(real->MarkStarted(id, 2, "", "", "").ok());
  LostAnswerStore store(*real, /*fail_every=*/2);
  SampleRecorderOptions options;
  options.flush_period_ms = 5;
  SampleRecorder recorder(store, id, options);
  constexpr int kSamples = 600;
  for (int i = 0; i < kSamples; ++i) {
    Sample s;
    s.t_us = 1000 + i;
    s.visible = true;
    s.tip[0] = i;
    ASSERT_TRUE(recorder.Add(s));
    if (i % 50 == 0) recorder.AddEvent({s.t_us, EventKind::kShot, "ap"});
    if (i % 20 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(3));
  }
  ASSERT_TRUE(recorder.Stop().ok());
  EXPECT_GT(store.lost_answers.load(), 2);  // retries really happened
  const auto samples = real->LoadSamples(id).value();
  ASSERT_EQ(samples.size(), static_cast<size_t>(kSamples));
  for (int i = 0; i < kSamples; ++i) ASSERT_EQ(samples[i].t_us, 1000 + i) << i;
  EXPECT_EQ(real->GetSession(id).value()->sample_count, kSamples);
  EXPECT_EQ(real->LoadEvents(id).value().size(), static_cast<size_t>(kSamples / 50));
}

}  // namespace
}  // namespace station::server::sessions
