// How the agent checks the server's certificate on wss:// (and the https://
// still uploads): a CA file, a pinned SHA-256 fingerprint (the one
// `station-server --tls auto` prints), or the system's CAs. Beast-free.
#pragma once

#include <string>

#include "core/result.h"

namespace station::agent {

struct TlsVerify {
  std::string ca_file;     // --ca: PEM of the CA (or the self-signed cert itself)
  std::string pin_sha256;  // --pin: 64 hex digits, ':' allowed, any case

  // At most one of the two; a pin must be 32 bytes of hex; the CA file must exist.
  core::Status Validate() const;
};

}  // namespace station::agent
