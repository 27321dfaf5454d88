// Tests of `--tls auto`: the certificate made once, kept, with a 0600 key.
#include "server/app/self_signed_cert.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/io/file_io.h"
#include "core/io/tls_fingerprint.h"

namespace station::server::app {
namespace {

std::filesystem::path TempDir(const std::string& name) {
  auto dir =
      std::filesystem::temp_directory_path() / ("station_tls_" + std::to_string(::getpid()) + name);
  std::filesystem::remove_all(dir);
  return dir;
}

TEST(SelfSignedCert, MadeOnceWithAPrivateKeyAndKept) {
  const auto dir = TempDir("auto");
  auto first = ResolveTls("auto", "", "", dir);
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_TRUE(first->generated);
  struct stat st {};
  ASSERT_EQ(::stat(first->key.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  auto key = core::ReadTextFile(first->key, 1 << 16);
  ASSERT_TRUE(key.ok());
  EXPECT_NE(key->find("BEGIN PRIVATE KEY"), std::string::npos);
  auto fingerprint = core::CertificateFingerprintOfFile(first->cert);
  ASSERT_TRUE(fingerprint.ok()) << fingerprint.error().message;
  EXPECT_EQ(fingerprint->size(), 64u);
  // A restart keeps the certificate: pinned agents keep working.
  auto second = ResolveTls("auto", "", "", dir);
  ASSERT_TRUE(second.ok());
  EXPECT_FALSE(second->generated);
  EXPECT_EQ(core::CertificateFingerprintOfFile(second->cert).value(), *fingerprint);
  // Another data folder, another key.
  auto other = EnsureSelfSignedCertificate(TempDir("other"), {"station"});
  ASSERT_TRUE(other.ok());
  EXPECT_NE(core::CertificateFingerprintOfFile(other->cert).value(), *fingerprint);
  std::filesystem::remove_all(dir);
  std::filesystem::remove_all(TempDir("other"));
}

TEST(SelfSignedCert, OptionErrorsNameTheOption) {
  EXPECT_FALSE(ResolveTls("yes", "", "", TempDir("x")).ok());
  EXPECT_FALSE(ResolveTls("auto", "c.pem", "k.pem", TempDir("x")).ok());
  auto half = ResolveTls("", "c.pem", "", TempDir("x"));
  ASSERT_FALSE(half.ok());
  EXPECT_NE(half.error().message.find("--tls-key"), std::string::npos);
  auto none = ResolveTls("", "", "", TempDir("x"));
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->cert.empty());
}

TEST(Fingerprint, NormalizesWhatOperatorsType) {
  const std::string hex(64, 'a');
  EXPECT_EQ(core::NormalizeFingerprint(hex), hex);
  std::string colons;
  for (int i = 0; i < 32; ++i) colons += std::string(i ? ":" : "") + "AA";
  EXPECT_EQ(core::NormalizeFingerprint(colons), hex);
  EXPECT_EQ(core::NormalizeFingerprint("abc"), "");
  EXPECT_EQ(core::NormalizeFingerprint(std::string(64, 'g')), "");
}

}  // namespace
}  // namespace station::server::app
