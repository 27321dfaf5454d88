// Fingerprints with OpenSSL's X509_digest.
#include "core/io/tls_fingerprint.h"

#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>

#include <cctype>
#include <cstdio>

namespace station::core {

std::string CertificateFingerprint(x509_st* certificate) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  if (X509_digest(certificate, EVP_sha256(), digest, &length) != 1) return "";
  static constexpr char kHex[] = "0123456789abcdef";
  std::string hex;
  for (unsigned int i = 0; i < length; ++i) {
    hex += kHex[digest[i] >> 4];
    hex += kHex[digest[i] & 15];
  }
  return hex;
}

Result<std::string> CertificateFingerprintOfFile(const std::filesystem::path& cert_pem) {
  std::FILE* file = std::fopen(cert_pem.c_str(), "rb");
  if (!file) return Fail("certificate " + cert_pem.string() + ": cannot open it");
  X509* cert = PEM_read_X509(file, nullptr, nullptr, nullptr);
  std::fclose(file);
  if (!cert) return Fail("certificate " + cert_pem.string() + ": no PEM certificate in it");
  std::string hex = CertificateFingerprint(cert);
  X509_free(cert);
  if (hex.empty()) return Fail("certificate " + cert_pem.string() + ": cannot hash it");
  return hex;
}

std::string NormalizeFingerprint(std::string_view text) {
  std::string hex;
  for (const char c : text) {
    if (c == ':') continue;
    if (!std::isxdigit(static_cast<unsigned char>(c))) return "";
    hex += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  return hex.size() == 64 ? hex : "";
}

}  // namespace station::core
