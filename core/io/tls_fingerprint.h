// The SHA-256 fingerprint of a TLS certificate: what the server prints and
// serves (GET /api/health) and what `pi-agent --pin` compares against.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

#include "core/result.h"

struct x509_st;  // OpenSSL's X509, kept out of this header

namespace station::core {

// SHA-256 of the certificate's DER as 64 lower-case hex digits; "" if OpenSSL
// cannot encode it.
std::string CertificateFingerprint(x509_st* certificate);
// The same for the first certificate of a PEM file; error names the file.
Result<std::string> CertificateFingerprintOfFile(const std::filesystem::path& cert_pem);

// A fingerprint as an operator may type it (hex in any case, with or without
// ':' separators, as `openssl x509 -fingerprint -sha256` prints it) in the
// 64-digit lower-case form; "" when it is not 32 bytes of hex.
std::string NormalizeFingerprint(std::string_view text);

}  // namespace station::core
