// CPU DRR ray casting (Joseph 1982) with block empty-space skipping.
#include "ct/cpu_drr_renderer.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <random>
#include <thread>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "core/check.h"

namespace station::ct {

using core::Fail;

namespace {

constexpr int kBlock = 8;  // empty-space skipping granularity, voxels

}  // namespace

core::Status DrrOptions::Validate() const {
  if (!(mu_water_per_mm > 0) || !std::isfinite(mu_water_per_mm) || mu_water_per_mm > 1) {
    return Fail("DRR options: mu_water_per_mm must be in (0, 1]");
  }
  if (!std::isfinite(air_threshold_hu)) return Fail("DRR options: air_threshold_hu not finite");
  if (!auto_window && !(window_high > window_low)) {
    return Fail("DRR options: window_high must exceed window_low");
  }
  if (!(gamma > 0) || !std::isfinite(gamma)) return Fail("DRR options: gamma must be positive");
  if (!(collimator_fraction > 0) || collimator_fraction > 2) {
    return Fail("DRR options: collimator_fraction must be in (0, 2]");
  }
  if (!(noise_photons >= 0) || !std::isfinite(noise_photons)) {
    return Fail("DRR options: noise_photons must be >= 0");
  }
  if (threads < 0 || threads > 256) return Fail("DRR options: threads must be in [0, 256]");
  if (ray_pitch_px < 0 || ray_pitch_px > 16) return Fail("DRR options: ray_pitch_px must be 0..16");
  return core::OkStatus();
}

int RayPitchPx(const Volume& volume, const View& view, const DrrOptions& options) {
  if (options.ray_pitch_px > 0) return options.ray_pitch_px;
  // Projected width of the smallest voxel at the isocentre, in pixels:
  // magnification sdd / sid (the isocentre sits sid from the source).
  const double footprint_px =
      volume.spacing_mm().minCoeff() * view.sdd_mm / view.sid_mm / view.pixel_mm;
  return std::clamp(static_cast<int>(std::floor(footprint_px)), 1, 4);
}

Image8 DrrRenderer::Render(const Volume& volume, const View& view,
                           const DrrOptions& options) const {
  return ToFluoroscopy(
      LineIntegralsAtPitch(volume, view, options, RayPitchPx(volume, view, options)), options);
}

Collimator::Collimator(int w, int h, const DrrOptions& options)
    : on(options.collimator),
      cx(0.5 * (w - 1)),
      cy(0.5 * (h - 1)),
      radius(options.collimator_fraction * 0.5 * std::min(w, h)) {}

std::uint8_t FluoroscopyPixel(double line_integral, const DisplayWindow& window, double gamma) {
  // Windowed attenuation t in [0, 1]; fluoroscopy shows 1 - t (bone dark).
  const double scale = 1.0 / (window.high - window.low);
  double t = std::clamp((line_integral - window.low) * scale, 0.0, 1.0);
  if (gamma != 1.0) t = std::pow(t, gamma);
  return static_cast<std::uint8_t>(std::lround(255.0 * (1.0 - t)));
}

DisplayWindow FluoroscopyWindow(const ImageF& l, const DrrOptions& options) {
  DisplayWindow window{options.window_low, options.window_high};
  if (!options.auto_window) return window;
  const Collimator collimator(l.width, l.height, options);
  std::vector<float> field;
  field.reserve(l.pixels.size());
  for (int v = 0; v < l.height; ++v) {
    for (int u = 0; u < l.width; ++u) {
      if (collimator.Inside(u, v)) field.push_back(l.at(u, v));
    }
  }
  if (!field.empty()) {
    auto percentile = [&](double p) {
      const auto n = static_cast<long>(p * static_cast<double>(field.size() - 1));
      std::nth_element(field.begin(), field.begin() + n, field.end());
      return static_cast<double>(field[static_cast<std::size_t>(n)]);
    };
    window.low = percentile(0.005);
    window.high = percentile(0.995);
  }
  if (!(window.high > window.low + 1e-6)) window.high = window.low + 1.0;  // flat: show it bright
  return window;
}

Image8 ToFluoroscopy(const ImageF& line_integrals, const DrrOptions& options) {
  const core::Status valid = options.Validate();
  STATION_CHECK(valid.ok(), "ToFluoroscopy: " + valid.error().message);
  const int w = line_integrals.width;
  const int h = line_integrals.height;
  ImageF l = line_integrals;
  if (options.noise_photons > 0) {
    // Counts N ~ Poisson(N0 exp(-L)) ~ Normal(m, sqrt(m)); L' = -ln(N / N0).
    std::mt19937 rng(options.noise_seed);
    std::normal_distribution<float> normal(0.0f, 1.0f);
    const auto n0 = static_cast<float>(options.noise_photons);
    for (float& value : l.pixels) {
      const float mean = n0 * std::exp(-value);
      const float counts = std::max(mean + std::sqrt(mean) * normal(rng), 0.5f);
      value = -std::log(counts / n0);
    }
  }
  const Collimator collimator(w, h, options);
  const DisplayWindow window = FluoroscopyWindow(l, options);
  Image8 out(w, h, 0);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      if (collimator.Inside(u, v))
        out.at(u, v) = FluoroscopyPixel(l.at(u, v), window, options.gamma);
    }
  }
  return out;
}

struct CpuDrrRenderer::Prepared {
  std::uint64_t serial = 0;
  double mu_water = 0;
  double air_threshold = 0;
  // mu per voxel on the grid padded with one zero voxel below and two above
  // each axis, so every bilinear read of a clipped ray is in bounds, stored as
  // uint16 in units of mu_per_unit (1/mm; the largest mu / 65535, so the
  // rounding error is below 1/131070 of the largest mu), plus one trailing
  // element for the 32-bit pair loads.
  Eigen::Vector3i padded;
  std::vector<std::uint16_t> q;
  double mu_per_unit = 1.0;
  Eigen::Vector3i blocks;
  std::vector<std::uint8_t> occupied;  // per 8^3 block: may a sample in it be nonzero
  Eigen::Affine3d padded_index_from_patient;
};

CpuDrrRenderer::CpuDrrRenderer(bool use_simd) : use_simd_(use_simd) {}
CpuDrrRenderer::~CpuDrrRenderer() = default;

std::shared_ptr<const CpuDrrRenderer::Prepared> CpuDrrRenderer::Prepare(
    const Volume& volume, const DrrOptions& options) const {
  {
    std::lock_guard lock(mutex_);
    for (const auto& p : cache_) {
      if (p->serial == volume.serial() && p->mu_water == options.mu_water_per_mm &&
          p->air_threshold == options.air_threshold_hu) {
        return p;
      }
    }
  }
  auto p = std::make_shared<Prepared>();
  p->serial = volume.serial();
  p->mu_water = options.mu_water_per_mm;
  p->air_threshold = options.air_threshold_hu;
  const Eigen::Vector3i& n = volume.dims();
  p->padded = n + Eigen::Vector3i::Constant(3);
  STATION_CHECK(std::int64_t{p->padded.x()} * p->padded.y() * p->padded.z() < (1ll << 31) - 1,
                "CpuDrrRenderer: volume too large for 32-bit voxel offsets");
  const std::size_t px = static_cast<std::size_t>(p->padded.x());
  const std::size_t pxy = px * static_cast<std::size_t>(p->padded.y());
  p->blocks = (p->padded + Eigen::Vector3i::Constant(kBlock - 1)) / kBlock;
  const auto mu_w = static_cast<float>(options.mu_water_per_mm);
  const auto air = static_cast<float>(options.air_threshold_hu);
  auto mu_of = [&](float h) { return h < air ? 0.0f : std::max(0.0f, mu_w * (1.0f + h * 0.001f)); };
  const std::vector<float>& hu = volume.hu();
  // mu grows with HU, so the largest mu is that of the largest HU.
  // (HuRange: a plain loop, ~5x std::max_element on a head CT.)
  const float mu_max = hu.empty() ? 0.0f : mu_of(volume.HuRange().second);
  p->mu_per_unit = mu_max > 0 ? static_cast<double>(mu_max) / 65535.0 : 1.0;
  const auto units_per_mu = static_cast<float>(1.0 / p->mu_per_unit);
  p->q.assign(pxy * static_cast<std::size_t>(p->padded.z()) + 1, 0);
  // A sample of block b (its plane in b along the ray's dominant axis, its
  // in-plane coordinates' floor in b) reads voxels 8 b .. 8 b + 8 along each
  // in-plane axis, so a block is occupied when that range holds attenuation:
  // a voxel marks its own block and, on a block's first layer, the block
  // below. Per row: the x blocks it marks, then those rows' y and z blocks.
  p->occupied.assign(static_cast<std::size_t>(p->blocks.x()) * p->blocks.y() * p->blocks.z(), 0);
  std::vector<std::uint8_t> row_blocks(static_cast<std::size_t>(p->blocks.x()));
  for (int k = 0; k < n.z(); ++k) {
    for (int j = 0; j < n.y(); ++j) {
      const std::size_t src = (static_cast<std::size_t>(k) * n.y() + j) * n.x();
      const std::size_t dst = (k + 1) * pxy + (j + 1) * px + 1;
      std::uint8_t any = 0;
      for (int i = 0; i < n.x(); ++i) {
        const std::uint16_t value = static_cast<std::uint16_t>(
            std::min(mu_of(hu[src + i]) * units_per_mu + 0.5f, 65535.0f));
        p->q[dst + i] = value;
        any |= value != 0 ? 1 : 0;
      }
      if (any == 0) continue;
      std::fill(row_blocks.begin(), row_blocks.end(), 0);
      for (int x = 1; x <= n.x(); ++x) {
        if (p->q[dst + x - 1] == 0) continue;
        row_blocks[static_cast<std::size_t>(x / kBlock)] = 1;
        if (x % kBlock == 0) row_blocks[static_cast<std::size_t>(x / kBlock - 1)] = 1;
      }
      const int y = j + 1;
      const int z = k + 1;
      for (int bz = (z % kBlock == 0 ? z / kBlock - 1 : z / kBlock); bz <= z / kBlock; ++bz) {
        for (int by = (y % kBlock == 0 ? y / kBlock - 1 : y / kBlock); by <= y / kBlock; ++by) {
          std::uint8_t* out = p->occupied.data() +
                              static_cast<std::size_t>(p->blocks.x()) * (by + p->blocks.y() * bz);
          for (int bx = 0; bx < p->blocks.x(); ++bx)
            out[bx] |= row_blocks[static_cast<std::size_t>(bx)];
        }
      }
    }
  }
  Eigen::Affine3d shift = Eigen::Affine3d::Identity();
  shift.translation() = Eigen::Vector3d::Ones();
  p->padded_index_from_patient = shift * volume.IndexFromPatient();

  std::lock_guard lock(mutex_);
  cache_.push_back(p);
  constexpr std::size_t kCacheSize = 4;
  if (cache_.size() > kCacheSize) cache_.erase(cache_.begin());
  return p;
}

namespace {

constexpr int kLanes = 16;  // rays per packet: neighbouring node columns of one row

// One ray in index space, sampled at the planes m = m_lo..m_hi of its
// dominant axis k, where its in-plane coordinates are a = a_base + m a_slope
// and b = b_base + m b_slope (axes a = k + 1, b = k + 2 mod 3).
struct RaySetup {
  int k = -1;      // -1: the ray misses the volume box
  int group = -1;  // 2 k + (ray runs towards +k): rays marched together share it
  int m_lo = 0;
  int m_hi = -1;
  float a_base = 0, a_slope = 0, b_base = 0, b_slope = 0;
  double step_mm = 0;  // path length between planes
};

// A run of planes m0..m1 sampled for a packet of rays that share the
// dominant axis k. The in-plane axes are s (slow) and f (fast); when f is
// the x axis its two neighbours f, f + 1 are adjacent uint16s and one 32-bit
// load reads both. acc[l] += sum over m of the bilinear sample of lane l (in
// quantised units), in plane order. Samples clamped to the padded box border
// read only padding (or carry zero weight on padding), so they add exactly
// 0; inactive lanes are parked outside the box.
struct RunArgs {
  const std::uint16_t* q;
  int stride_k, stride_s, stride_f;
  float s_max, f_max;
  const float* s_base;
  const float* s_slope;
  const float* f_base;
  const float* f_slope;
};

void SumRunScalar(const RunArgs& r, int m0, int m1, float* acc) {
  for (int l = 0; l < kLanes; ++l) {
    float sum = acc[l];
    for (int m = m0; m <= m1; ++m) {
      const float fm = static_cast<float>(m);
      const float fs = std::min(std::max(r.s_base[l] + fm * r.s_slope[l], 0.0f), r.s_max);
      const float ff = std::min(std::max(r.f_base[l] + fm * r.f_slope[l], 0.0f), r.f_max);
      const int is = static_cast<int>(fs);
      const int jf = static_cast<int>(ff);
      const float ws = fs - static_cast<float>(is);
      const float wf = ff - static_cast<float>(jf);
      const std::uint16_t* at = r.q + m * r.stride_k + is * r.stride_s + jf * r.stride_f;
      const float v00 = at[0];
      const float v01 = at[r.stride_f];
      const float v10 = at[r.stride_s];
      const float v11 = at[r.stride_s + r.stride_f];
      const float lo = v00 + wf * (v01 - v00);
      const float hi = v10 + wf * (v11 - v10);
      sum += lo + ws * (hi - lo);
    }
    acc[l] = sum;
  }
}

// In-plane extent of the lanes that cross planes c..e (lane l when m_lo[l] <=
// e and m_hi[l] >= c): {a_lo, a_hi, b_lo, b_hi}; a_lo > a_hi when none does.
struct Extent {
  float a_lo, a_hi, b_lo, b_hi;
};

Extent LaneExtentScalar(const float* a_base, const float* a_slope, const float* b_base,
                        const float* b_slope, const int* m_lo, const int* m_hi, int c, int e) {
  const auto f0 = static_cast<float>(c);
  const auto f1 = static_cast<float>(e);
  Extent x{std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity(),
           std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()};
  for (int l = 0; l < kLanes; ++l) {
    if (m_hi[l] < c || m_lo[l] > e) continue;
    const float a0 = a_base[l] + f0 * a_slope[l];
    const float a1 = a_base[l] + f1 * a_slope[l];
    const float b0 = b_base[l] + f0 * b_slope[l];
    const float b1 = b_base[l] + f1 * b_slope[l];
    x.a_lo = std::min({x.a_lo, a0, a1});
    x.a_hi = std::max({x.a_hi, a0, a1});
    x.b_lo = std::min({x.b_lo, b0, b1});
    x.b_hi = std::max({x.b_hi, b0, b1});
  }
  return x;
}

#if defined(__x86_64__)
// The same with AVX2, eight lanes per instruction and all kLanes lanes per
// plane step: neighbouring rays read neighbouring voxels of one plane, so
// the gathers mostly hit one or two cache lines. With f = x, two gathers of
// voxel pairs per eight lanes; otherwise four (each 32-bit load's upper half,
// the next voxel, is dropped; q has a trailing element for the last one).
template <bool kPairs>
__attribute__((target("avx2,fma"))) void SumRunAvx2(const RunArgs& r, int m0, int m1, float* acc) {
  constexpr int kVectors = kLanes / 8;
  constexpr int kAhead = 4;  // planes
  const __m256 zero = _mm256_setzero_ps();
  const __m256 s_max = _mm256_set1_ps(r.s_max);
  const __m256 f_max = _mm256_set1_ps(r.f_max);
  const __m256i stride_s = _mm256_set1_epi32(r.stride_s);
  const __m256i stride_f = _mm256_set1_epi32(r.stride_f);
  const __m256i low16 = _mm256_set1_epi32(0xffff);
  const int* q = reinterpret_cast<const int*>(r.q);  // 32-bit loads at 2-byte offsets
  __m256 sum[kVectors];
  for (int g = 0; g < kVectors; ++g) sum[g] = _mm256_loadu_ps(acc + 8 * g);
  for (int m = m0; m <= m1; ++m) {
    const __m256 fm = _mm256_set1_ps(static_cast<float>(m));
    const __m256i plane = _mm256_set1_epi32(m * r.stride_k);
#pragma GCC unroll 4
    for (int g = 0; g < kVectors; ++g) {
      const __m256 fs =
          _mm256_min_ps(_mm256_max_ps(_mm256_fmadd_ps(fm, _mm256_loadu_ps(r.s_slope + 8 * g),
                                                      _mm256_loadu_ps(r.s_base + 8 * g)),
                                      zero),
                        s_max);
      const __m256 ff =
          _mm256_min_ps(_mm256_max_ps(_mm256_fmadd_ps(fm, _mm256_loadu_ps(r.f_slope + 8 * g),
                                                      _mm256_loadu_ps(r.f_base + 8 * g)),
                                      zero),
                        f_max);
      const __m256i is = _mm256_cvttps_epi32(fs);
      const __m256i jf = _mm256_cvttps_epi32(ff);
      const __m256 ws = _mm256_sub_ps(fs, _mm256_cvtepi32_ps(is));
      const __m256 wf = _mm256_sub_ps(ff, _mm256_cvtepi32_ps(jf));
      const __m256i row = _mm256_add_epi32(plane, _mm256_mullo_epi32(is, stride_s));
      __m256 v00, v01, v10, v11;
      if constexpr (kPairs) {
        const __m256i i0 = _mm256_add_epi32(row, jf);
        if (g == 0 || g == kVectors - 1) {
          // The hardware prefetchers do not follow gathers: fetch the
          // packet's two rows kAhead planes on (prefetches never fault).
          const int at = g == 0 ? _mm256_extract_epi32(i0, 0) : _mm256_extract_epi32(i0, 7);
          const std::uintptr_t ahead =
              reinterpret_cast<std::uintptr_t>(r.q) +
              2 * static_cast<std::uintptr_t>(static_cast<unsigned>(at + kAhead * r.stride_k));
          _mm_prefetch(reinterpret_cast<const char*>(ahead), _MM_HINT_T0);
          _mm_prefetch(reinterpret_cast<const char*>(ahead + 2 * static_cast<unsigned>(r.stride_s)),
                       _MM_HINT_T0);
        }
        const __m256i g0 = _mm256_i32gather_epi32(q, i0, 2);
        const __m256i g1 = _mm256_i32gather_epi32(q, _mm256_add_epi32(i0, stride_s), 2);
        v00 = _mm256_cvtepi32_ps(_mm256_and_si256(g0, low16));
        v01 = _mm256_cvtepi32_ps(_mm256_srli_epi32(g0, 16));
        v10 = _mm256_cvtepi32_ps(_mm256_and_si256(g1, low16));
        v11 = _mm256_cvtepi32_ps(_mm256_srli_epi32(g1, 16));
      } else {
        const __m256i i00 = _mm256_add_epi32(row, _mm256_mullo_epi32(jf, stride_f));
        const __m256i i10 = _mm256_add_epi32(i00, stride_s);
        const __m256i g00 = _mm256_i32gather_epi32(q, i00, 2);
        const __m256i g01 = _mm256_i32gather_epi32(q, _mm256_add_epi32(i00, stride_f), 2);
        const __m256i g10 = _mm256_i32gather_epi32(q, i10, 2);
        const __m256i g11 = _mm256_i32gather_epi32(q, _mm256_add_epi32(i10, stride_f), 2);
        v00 = _mm256_cvtepi32_ps(_mm256_and_si256(g00, low16));
        v01 = _mm256_cvtepi32_ps(_mm256_and_si256(g01, low16));
        v10 = _mm256_cvtepi32_ps(_mm256_and_si256(g10, low16));
        v11 = _mm256_cvtepi32_ps(_mm256_and_si256(g11, low16));
      }
      const __m256 lo = _mm256_fmadd_ps(wf, _mm256_sub_ps(v01, v00), v00);
      const __m256 hi = _mm256_fmadd_ps(wf, _mm256_sub_ps(v11, v10), v10);
      sum[g] = _mm256_add_ps(sum[g], _mm256_fmadd_ps(ws, _mm256_sub_ps(hi, lo), lo));
    }
  }
  for (int g = 0; g < kVectors; ++g) _mm256_storeu_ps(acc + 8 * g, sum[g]);
}

__attribute__((target("avx2,fma"))) inline float HorizontalMin(__m256 v) {
  __m128 m = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  m = _mm_min_ps(m, _mm_movehl_ps(m, m));
  m = _mm_min_ss(m, _mm_shuffle_ps(m, m, 1));
  return _mm_cvtss_f32(m);
}

__attribute__((target("avx2,fma"))) inline float HorizontalMax(__m256 v) {
  __m128 m = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  m = _mm_max_ps(m, _mm_movehl_ps(m, m));
  m = _mm_max_ss(m, _mm_shuffle_ps(m, m, 1));
  return _mm_cvtss_f32(m);
}

__attribute__((target("avx2,fma"))) Extent LaneExtentAvx2(const float* a_base, const float* a_slope,
                                                          const float* b_base, const float* b_slope,
                                                          const int* m_lo, const int* m_hi, int c,
                                                          int e) {
  const __m256 f0 = _mm256_set1_ps(static_cast<float>(c));
  const __m256 f1 = _mm256_set1_ps(static_cast<float>(e));
  const __m256i vc = _mm256_set1_epi32(c);
  const __m256i ve = _mm256_set1_epi32(e);
  const __m256 inf = _mm256_set1_ps(std::numeric_limits<float>::infinity());
  const __m256 neg_inf = _mm256_set1_ps(-std::numeric_limits<float>::infinity());
  __m256 a_lo = inf, a_hi = neg_inf, b_lo = inf, b_hi = neg_inf;
  for (int g = 0; g < kLanes; g += 8) {
    const __m256i lo = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(m_lo + g));
    const __m256i hi = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(m_hi + g));
    // Lanes outside: m_hi < c or m_lo > e.
    const __m256 out = _mm256_castsi256_ps(
        _mm256_or_si256(_mm256_cmpgt_epi32(vc, hi), _mm256_cmpgt_epi32(lo, ve)));
    const __m256 ab = _mm256_loadu_ps(a_base + g);
    const __m256 as = _mm256_loadu_ps(a_slope + g);
    const __m256 bb = _mm256_loadu_ps(b_base + g);
    const __m256 bs = _mm256_loadu_ps(b_slope + g);
    const __m256 a0 = _mm256_fmadd_ps(f0, as, ab);
    const __m256 a1 = _mm256_fmadd_ps(f1, as, ab);
    const __m256 b0 = _mm256_fmadd_ps(f0, bs, bb);
    const __m256 b1 = _mm256_fmadd_ps(f1, bs, bb);
    a_lo = _mm256_min_ps(a_lo, _mm256_blendv_ps(_mm256_min_ps(a0, a1), inf, out));
    a_hi = _mm256_max_ps(a_hi, _mm256_blendv_ps(_mm256_max_ps(a0, a1), neg_inf, out));
    b_lo = _mm256_min_ps(b_lo, _mm256_blendv_ps(_mm256_min_ps(b0, b1), inf, out));
    b_hi = _mm256_max_ps(b_hi, _mm256_blendv_ps(_mm256_max_ps(b0, b1), neg_inf, out));
  }
  return Extent{HorizontalMin(a_lo), HorizontalMax(a_hi), HorizontalMin(b_lo), HorizontalMax(b_hi)};
}

bool HaveAvx2() {
  static const bool have = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return have;
}
#else
bool HaveAvx2() { return false; }

Extent LaneExtentAvx2(const float* a_base, const float* a_slope, const float* b_base,
                      const float* b_slope, const int* m_lo, const int* m_hi, int c, int e) {
  return LaneExtentScalar(a_base, a_slope, b_base, b_slope, m_lo, m_hi, c, e);
}
template <bool kPairs>
void SumRunAvx2(const RunArgs& r, int m0, int m1, float* acc) {
  SumRunScalar(r, m0, m1, acc);
}
#endif

}  // namespace

ImageF CpuDrrRenderer::LineIntegrals(const Volume& volume, const View& view,
                                     const DrrOptions& options) const {
  return LineIntegralsAtPitch(volume, view, options, 1);
}

namespace {

// Rays go through the node pixels: every pitch-th pixel plus the last.
std::vector<int> NodePixels(int size, int pitch_px) {
  std::vector<int> at;
  for (int x = 0; x < size - 1; x += pitch_px) at.push_back(x);
  at.push_back(size - 1);
  return at;
}

// What every stage of one render reads: the prepared volume, the view's
// rays in padded index space, and the node pixels the rays go through.
struct RenderState {
  RenderState(const CpuDrrRenderer::Prepared& prepared, const View& view, int pitch_px,
              bool use_simd)
      : p(prepared),
        node_u(NodePixels(view.width, pitch_px)),
        node_v(NodePixels(view.height, pitch_px)),
        // Rays from P alone: source c = -M^-1 p4, direction of pixel (u, v) is
        // M^-1 (u, v, 1) (Hartley & Zisserman eq. 6.14), oriented towards depth > 0.
        m_inv(view.P.leftCols<3>().inverse()),
        principal(view.P.row(2).head<3>().transpose()),
        index_linear(prepared.padded_index_from_patient.linear()),
        source_index(prepared.padded_index_from_patient * SourceOf(view.P)),
        strides{1, prepared.padded.x(), prepared.padded.x() * prepared.padded.y()},
        block_strides{1, prepared.blocks.x(), prepared.blocks.x() * prepared.blocks.y()},
        box_max{prepared.padded.x() - 2.0, prepared.padded.y() - 2.0, prepared.padded.z() - 2.0},
        simd(use_simd && HaveAvx2()) {}

  const CpuDrrRenderer::Prepared& p;
  const std::vector<int> node_u, node_v;
  const Eigen::Matrix3d m_inv;
  const Eigen::Vector3d principal;  // depth direction
  const Eigen::Matrix3d index_linear;
  const Eigen::Vector3d source_index;
  const int strides[3];
  const int block_strides[3];
  const double box_max[3];
  const bool simd;
};

// The ray through pixel (u, v), clipped to the padded box [0, n + 1] by
// slabs (Kay & Kajiya 1986).
inline RaySetup SetupRay(const RenderState& s, int u, int v) {
  RaySetup ray;
  Eigen::Vector3d dir = s.m_inv * Eigen::Vector3d(u, v, 1.0);
  if (dir.dot(s.principal) < 0) dir = -dir;
  dir.normalize();
  const Eigen::Vector3d d = s.index_linear * dir;  // index units per mm
  const Eigen::Vector3d& source_index = s.source_index;
  double t0 = 0.0;
  double t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (source_index[a] < 0 || source_index[a] > s.box_max[a]) t1 = -1;
      continue;
    }
    double ta = (0.0 - source_index[a]) / d[a];
    double tb = (s.box_max[a] - source_index[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  if (!(t1 > t0)) return ray;
  int k = 0;
  d.cwiseAbs().maxCoeff(&k);
  const int a = (k + 1) % 3;
  const int b = (k + 2) % 3;
  const double ck0 = source_index[k] + t0 * d[k];
  const double ck1 = source_index[k] + t1 * d[k];
  ray.m_lo = static_cast<int>(std::ceil(std::min(ck0, ck1) - 1e-9));
  ray.m_hi = std::min(static_cast<int>(std::floor(std::max(ck0, ck1) + 1e-9)), s.p.padded[k] - 2);
  if (ray.m_hi < ray.m_lo) return ray;
  ray.k = k;
  ray.group = 2 * k + (d[k] > 0 ? 1 : 0);
  const double a_slope = d[a] / d[k];
  const double b_slope = d[b] / d[k];
  ray.a_slope = static_cast<float>(a_slope);
  ray.b_slope = static_cast<float>(b_slope);
  ray.a_base = static_cast<float>(source_index[a] - source_index[k] * a_slope);
  ray.b_base = static_cast<float>(source_index[b] - source_index[k] * b_slope);
  ray.step_mm = 1.0 / std::abs(d[k]);
  return ray;
}

// The lanes of one group of a packet as the kernels read them; the others
// are parked outside the box (they read as 0) with empty plane ranges.
struct Packet {
  int k = 0;            // dominant axis
  int m0 = 0, m1 = -1;  // union of the active lanes' planes
  alignas(32) float a_base[kLanes], a_slope[kLanes], b_base[kLanes], b_slope[kLanes];
  alignas(32) int lane_lo[kLanes], lane_hi[kLanes];  // planes; empty when inactive
};

inline void PackLanes(const RaySetup* rays, int group, Packet& packet) {
  packet.k = group / 2;
  packet.m0 = std::numeric_limits<int>::max();
  packet.m1 = -1;
  for (int l = 0; l < kLanes; ++l) {
    const RaySetup& ray = rays[l];
    const bool active = ray.group == group;
    packet.a_base[l] = active ? ray.a_base : -4.0f;
    packet.a_slope[l] = active ? ray.a_slope : 0.0f;
    packet.b_base[l] = active ? ray.b_base : -4.0f;
    packet.b_slope[l] = active ? ray.b_slope : 0.0f;
    packet.lane_lo[l] = active ? ray.m_lo : std::numeric_limits<int>::max();
    packet.lane_hi[l] = active ? ray.m_hi : std::numeric_limits<int>::min();
    if (active) {
      packet.m0 = std::min(packet.m0, ray.m_lo);
      packet.m1 = std::max(packet.m1, ray.m_hi);
    }
  }
}

// The kernels' view of a packet. In-plane axes: f is x where x is in the
// plane (pairs of adjacent voxels), else b.
inline RunArgs KernelArgs(const RenderState& s, const Packet& packet) {
  const int k = packet.k;
  const int a = (k + 1) % 3;
  const int b = (k + 2) % 3;
  const int s_axis = k == 2 ? b : a;
  const int f_axis = k == 2 ? a : b;
  return RunArgs{s.p.q.data(),
                 s.strides[k],
                 s.strides[s_axis],
                 s.strides[f_axis],
                 static_cast<float>(s.p.padded[s_axis] - 2),
                 static_cast<float>(s.p.padded[f_axis] - 2),
                 k == 2 ? packet.b_base : packet.a_base,
                 k == 2 ? packet.b_slope : packet.a_slope,
                 k == 2 ? packet.a_base : packet.b_base,
                 k == 2 ? packet.a_slope : packet.b_slope};
}

// acc += the samples of planes first..last (see RunArgs) with the kernel
// the CPU and the dominant axis allow.
inline void SumRun(const RenderState& s, int k, const RunArgs& args, int first, int last,
                   float* acc) {
  const bool pairs = k != 0;
  if (s.simd && pairs) {
    SumRunAvx2<true>(args, first, last, acc);
  } else if (s.simd) {
    SumRunAvx2<false>(args, first, last, acc);
  } else {
    SumRunScalar(args, first, last, acc);
  }
}

// Block index along `axis` of coordinate x.
inline int BlockOf(const RenderState& s, int axis, float x) {
  const float c = std::clamp(x, 0.0f, static_cast<float>(s.p.padded[axis] - 1));
  return static_cast<int>(c) / kBlock;
}

// Whether a lane of the packet may read attenuation in the block layer of
// planes c..e (a margin of 1e-3 voxel keeps float rounding of the samples
// inside the blocks tested).
inline bool LayerOccupied(const RenderState& s, const Packet& packet, int c, int e) {
  const int k = packet.k;
  const int a = (k + 1) % 3;
  const int b = (k + 2) % 3;
  const Extent x = s.simd ? LaneExtentAvx2(packet.a_base, packet.a_slope, packet.b_base,
                                           packet.b_slope, packet.lane_lo, packet.lane_hi, c, e)
                          : LaneExtentScalar(packet.a_base, packet.a_slope, packet.b_base,
                                             packet.b_slope, packet.lane_lo, packet.lane_hi, c, e);
  if (!(x.a_lo <= x.a_hi)) return false;
  const std::uint8_t* plane = s.p.occupied.data() + (c / kBlock) * s.block_strides[k];
  const int ba1 = BlockOf(s, a, x.a_hi + 1e-3f);
  const int bb0 = BlockOf(s, b, x.b_lo - 1e-3f);
  const int bb1 = BlockOf(s, b, x.b_hi + 1e-3f);
  for (int ba = BlockOf(s, a, x.a_lo - 1e-3f); ba <= ba1; ++ba) {
    for (int bb = bb0; bb <= bb1; ++bb) {
      if (plane[ba * s.block_strides[a] + bb * s.block_strides[b]] != 0) return true;
    }
  }
  return false;
}

// Sums the packet lanes of one group (dominant axis k and direction; the
// others are parked outside the box and read as 0) over the runs of planes
// where some of those lanes cross an occupied block. The extra planes of
// the union of the lanes' clipped ranges lie outside the box for a lane and
// add exactly 0 to it, so a ray's sum does not depend on its neighbours.
inline void MarchPacket(const RenderState& s, const RaySetup* rays, int group, float* sums) {
  Packet packet;
  PackLanes(rays, group, packet);
  for (int l = 0; l < kLanes; ++l) sums[l] = 0.0f;
  const RunArgs args = KernelArgs(s, packet);
  const int m1 = packet.m1;
  int run_start = -1;
  for (int c = packet.m0; c <= m1;) {
    const int next = std::min((c / kBlock + 1) * kBlock, m1 + 1);
    const bool occupied = LayerOccupied(s, packet, c, next - 1);
    if (occupied && run_start < 0) run_start = c;
    if (!occupied && run_start >= 0) {
      SumRun(s, packet.k, args, run_start, c - 1, sums);
      run_start = -1;
    }
    c = next;
  }
  if (run_start >= 0) SumRun(s, packet.k, args, run_start, m1, sums);
}

// Packets of kLanes neighbouring node columns of a row; lanes are grouped
// by dominant axis and direction (nearly always one group).
void RenderRow(const RenderState& s, int row, ImageF& out) {
  const int v = s.node_v[static_cast<std::size_t>(row)];
  for (int c0 = 0; c0 < out.width; c0 += kLanes) {
    RaySetup rays[kLanes];
    const int n = std::min(kLanes, out.width - c0);
    for (int l = 0; l < n; ++l)
      rays[l] = SetupRay(s, s.node_u[static_cast<std::size_t>(c0 + l)], v);
    bool done[kLanes] = {};
    for (int l = 0; l < n; ++l) {
      if (done[l] || rays[l].k < 0) continue;
      const int group = rays[l].group;
      alignas(32) float sums[kLanes];
      MarchPacket(s, rays, group, sums);
      for (int q = l; q < n; ++q) {
        if (rays[q].group != group) continue;
        out.at(c0 + q, row) =
            static_cast<float>(static_cast<double>(sums[q]) * s.p.mu_per_unit * rays[q].step_mm);
        done[q] = true;
      }
    }
  }
}

// Renders the node rays, rows spread over `threads` threads.
ImageF RenderNodes(const RenderState& s, int threads) {
  ImageF out(static_cast<int>(s.node_u.size()), static_cast<int>(s.node_v.size()), 0.0f);
  threads = std::min(threads, out.height);
  std::atomic<int> next_row{0};
  auto worker = [&] {
    for (int v = next_row.fetch_add(1); v < out.height; v = next_row.fetch_add(1)) {
      RenderRow(s, v, out);
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& thread : pool) thread.join();
  return out;
}

// Bilinear interpolation between the node rays.
ImageF InterpolateNodes(const ImageF& nodes, const std::vector<int>& node_u,
                        const std::vector<int>& node_v, int width, int height, int pitch_px) {
  ImageF full(width, height, 0.0f);
  std::vector<int> cell_u(static_cast<std::size_t>(width));
  std::vector<float> weight_u(static_cast<std::size_t>(width));
  for (int u = 0; u < width; ++u) {
    const int c = std::min(u / pitch_px, nodes.width - 2);
    cell_u[static_cast<std::size_t>(u)] = c;
    weight_u[static_cast<std::size_t>(u)] =
        static_cast<float>(u - node_u[static_cast<std::size_t>(c)]) /
        static_cast<float>(node_u[static_cast<std::size_t>(c) + 1] -
                           node_u[static_cast<std::size_t>(c)]);
  }
  for (int v = 0; v < height; ++v) {
    const int r = std::min(v / pitch_px, nodes.height - 2);
    const float wv = static_cast<float>(v - node_v[static_cast<std::size_t>(r)]) /
                     static_cast<float>(node_v[static_cast<std::size_t>(r) + 1] -
                                        node_v[static_cast<std::size_t>(r)]);
    for (int u = 0; u < width; ++u) {
      const int c = cell_u[static_cast<std::size_t>(u)];
      const float wu = weight_u[static_cast<std::size_t>(u)];
      const float top = nodes.at(c, r) + wu * (nodes.at(c + 1, r) - nodes.at(c, r));
      const float bottom = nodes.at(c, r + 1) + wu * (nodes.at(c + 1, r + 1) - nodes.at(c, r + 1));
      full.at(u, v) = top + wv * (bottom - top);
    }
  }
  return full;
}

}  // namespace

ImageF CpuDrrRenderer::LineIntegralsAtPitch(const Volume& volume, const View& view,
                                            const DrrOptions& options, int pitch_px) const {
  const core::Status valid = options.Validate();
  STATION_CHECK(valid.ok(), "CpuDrrRenderer: " + valid.error().message);
  STATION_CHECK(view.width > 0 && view.height > 0, "CpuDrrRenderer: empty view");
  STATION_CHECK(pitch_px >= 1 && pitch_px <= 16, "CpuDrrRenderer: pitch out of range");
  const std::shared_ptr<const Prepared> prepared = Prepare(volume, options);
  const RenderState state(*prepared, view, pitch_px, use_simd_);
  const int threads = options.threads > 0
                          ? options.threads
                          : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  ImageF nodes = RenderNodes(state, threads);
  if (pitch_px == 1) return nodes;
  return InterpolateNodes(nodes, state.node_u, state.node_v, view.width, view.height, pitch_px);
}

}  // namespace station::ct
