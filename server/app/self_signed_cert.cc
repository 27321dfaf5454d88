// Certificate generation with OpenSSL 3 (EVP_EC_gen, X509v3 SAN).
#include "server/app/self_signed_cert.h"

#include <openssl/bn.h>
#include <openssl/ec.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/rand.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <boost/asio/ip/address.hpp>
#include <memory>

#include "core/io/file_io.h"

namespace station::server::app {
namespace {

template <class T, void (*Free)(T*)>
struct Deleter {
  void operator()(T* p) const { Free(p); }
};
using KeyPtr = std::unique_ptr<EVP_PKEY, Deleter<EVP_PKEY, EVP_PKEY_free>>;
using CertPtr = std::unique_ptr<X509, Deleter<X509, X509_free>>;
using BioPtr = std::unique_ptr<BIO, Deleter<BIO, BIO_free_all>>;

constexpr long kValidSeconds = 10L * 365 * 24 * 3600;

std::string SubjectAltName(const std::vector<std::string>& names) {
  std::string san;
  for (const auto& name : names) {
    boost::system::error_code ec;
    boost::asio::ip::make_address(name, ec);
    san += (san.empty() ? "" : ",") + std::string(ec ? "DNS:" : "IP:") + name;
  }
  return san;
}

core::Status AddSubjectAltName(X509* cert, const std::vector<std::string>& names) {
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, cert, cert, nullptr, nullptr, 0);
  const std::string san = SubjectAltName(names);
  X509_EXTENSION* ext = X509V3_EXT_conf_nid(nullptr, &ctx, NID_subject_alt_name, san.c_str());
  if (!ext) return core::Fail("--tls auto: OpenSSL refused the names " + san);
  X509_add_ext(cert, ext, -1);
  X509_EXTENSION_free(ext);
  return core::OkStatus();
}

core::Result<CertPtr> MakeCertificate(EVP_PKEY* key, const std::vector<std::string>& names) {
  CertPtr cert(X509_new());
  X509_set_version(cert.get(), 2);  // v3: extensions
  unsigned char serial[16];
  RAND_bytes(serial, sizeof serial);
  serial[0] = static_cast<unsigned char>(serial[0] & 0x7f);  // positive
  BIGNUM* bn = BN_bin2bn(serial, sizeof serial, nullptr);
  BN_to_ASN1_INTEGER(bn, X509_get_serialNumber(cert.get()));
  BN_free(bn);
  X509_gmtime_adj(X509_getm_notBefore(cert.get()), -3600);  // agents' clocks may lag
  X509_gmtime_adj(X509_getm_notAfter(cert.get()), kValidSeconds);
  X509_set_pubkey(cert.get(), key);
  X509_NAME* subject = X509_get_subject_name(cert.get());
  X509_NAME_add_entry_by_txt(subject, "O", MBSTRING_ASC,
                             reinterpret_cast<const unsigned char*>("station-server"), -1, -1, 0);
  X509_NAME_add_entry_by_txt(subject, "CN", MBSTRING_ASC,
                             reinterpret_cast<const unsigned char*>(names.front().c_str()), -1, -1,
                             0);
  X509_set_issuer_name(cert.get(), subject);  // self-signed
  STATION_RETURN_IF_ERROR(AddSubjectAltName(cert.get(), names));
  if (X509_sign(cert.get(), key, EVP_sha256()) == 0)
    return core::Fail("--tls auto: cannot sign the certificate");
  return cert;
}

// PEM text of whatever `write` puts into a memory BIO.
template <class Write>
std::string Pem(Write write) {
  BioPtr bio(BIO_new(BIO_s_mem()));
  if (write(bio.get()) != 1) return "";
  char* data = nullptr;
  const long size = BIO_get_mem_data(bio.get(), &data);
  return std::string(data, static_cast<size_t>(size));
}

}  // namespace

std::vector<std::string> DefaultCertificateNames() {
  std::vector<std::string> names;
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) == 0 && host[0] != '\0') {
    names.emplace_back(host);
    if (std::string(host).find('.') == std::string::npos)
      names.push_back(std::string(host) + ".local");
  }
  names.insert(names.end(), {"localhost", "127.0.0.1", "::1"});
  return names;
}

core::Result<TlsFiles> EnsureSelfSignedCertificate(const std::filesystem::path& data_dir,
                                                   const std::vector<std::string>& names) {
  TlsFiles files{data_dir / "tls-cert.pem", data_dir / "tls-key.pem", false};
  std::error_code ec;
  if (std::filesystem::exists(files.cert, ec) && std::filesystem::exists(files.key, ec))
    return files;
  if (names.empty()) return core::Fail("--tls auto: the certificate needs at least one name");
  std::filesystem::create_directories(data_dir, ec);
  if (ec) return core::Fail("--data: cannot create '" + data_dir.string() + "': " + ec.message());
  KeyPtr key(EVP_EC_gen("P-256"));
  if (!key) return core::Fail("--tls auto: cannot generate a key");
  auto cert = MakeCertificate(key.get(), names);
  if (!cert.ok()) return cert.error();
  const std::string key_pem = Pem([&](BIO* b) {
    return PEM_write_bio_PrivateKey(b, key.get(), nullptr, nullptr, 0, nullptr, nullptr);
  });
  const std::string cert_pem = Pem([&](BIO* b) { return PEM_write_bio_X509(b, cert->get()); });
  if (key_pem.empty() || cert_pem.empty()) return core::Fail("--tls auto: cannot encode PEM");
  // The key is a secret: written under umask 077 (no moment it is readable
  // by others); the key first, so that a cert never exists without it.
  const mode_t old_mask = ::umask(077);
  auto written = core::WriteFileAtomic(files.key, key_pem);
  ::umask(old_mask);
  STATION_RETURN_IF_ERROR(written);
  STATION_RETURN_IF_ERROR(core::WriteFileAtomic(files.cert, cert_pem));
  files.generated = true;
  return files;
}

core::Result<TlsFiles> ResolveTls(const std::string& tls, const std::string& cert,
                                  const std::string& key, const std::filesystem::path& data_dir) {
  if (!tls.empty() && tls != "auto")
    return core::Fail("--tls '" + tls + "': the only value is 'auto' (else --tls-cert/--tls-key)");
  if (tls == "auto") {
    if (!cert.empty() || !key.empty())
      return core::Fail("--tls auto and --tls-cert/--tls-key: give one of them");
    return EnsureSelfSignedCertificate(data_dir, DefaultCertificateNames());
  }
  if (cert.empty() != key.empty())
    return core::Fail("--tls-cert and --tls-key go together (the certificate and its key)");
  return TlsFiles{cert, key, false};
}

}  // namespace station::server::app
