// `--tls auto`: a self-signed certificate made on first start and kept in the
// data folder, so that agents can pin its fingerprint across restarts.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/result.h"

namespace station::server::app {

struct TlsFiles {
  std::filesystem::path cert;  // PEM, 0644; empty: no TLS
  std::filesystem::path key;   // PEM, 0600
  bool generated = false;      // made now (else found from an earlier start)
};

// DATA/tls-cert.pem and DATA/tls-key.pem: reused when both exist, else made
// (EC P-256, SHA-256, valid 10 years) for `names` (DNS names or IP
// literals, the first also the subject's CN; at least one). The key is
// written with mode 0600 from its first byte.
core::Result<TlsFiles> EnsureSelfSignedCertificate(const std::filesystem::path& data_dir,
                                                   const std::vector<std::string>& names);

// What the certificate of `--tls auto` names: the host name (and NAME.local),
// localhost, 127.0.0.1 and ::1.
std::vector<std::string> DefaultCertificateNames();

// The command line's TLS choice: `tls` ("" or "auto"), or `cert` and `key`
// (both or neither); with none of them, no files (plain HTTP). Errors name
// the option that is wrong.
core::Result<TlsFiles> ResolveTls(const std::string& tls, const std::string& cert,
                                  const std::string& key, const std::filesystem::path& data_dir);

}  // namespace station::server::app
