// CPU DRR ray casting (Joseph 1982) with block empty-space skipping.
#include "ct/cpu_drr_renderer.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <random>
#include <thread>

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

Image8 ToFluoroscopy(const ImageF& line_integrals, const DrrOptions& options) {
  STATION_CHECK(options.Validate().ok(), "ToFluoroscopy: invalid options");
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
  const double cx = 0.5 * (w - 1);
  const double cy = 0.5 * (h - 1);
  const double radius = options.collimator_fraction * 0.5 * std::min(w, h);
  auto inside = [&](int u, int v) {
    if (!options.collimator) return true;
    const double du = u - cx;
    const double dv = v - cy;
    return du * du + dv * dv <= radius * radius;
  };
  double low = options.window_low;
  double high = options.window_high;
  if (options.auto_window) {
    std::vector<float> field;
    field.reserve(l.pixels.size());
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        if (inside(u, v)) field.push_back(l.at(u, v));
      }
    }
    if (!field.empty()) {
      auto percentile = [&](double p) {
        const auto n = static_cast<long>(p * static_cast<double>(field.size() - 1));
        std::nth_element(field.begin(), field.begin() + n, field.end());
        return static_cast<double>(field[static_cast<std::size_t>(n)]);
      };
      low = percentile(0.005);
      high = percentile(0.995);
    }
    if (!(high > low + 1e-6)) high = low + 1.0;  // a flat image: show it bright
  }
  Image8 out(w, h, 0);
  const double scale = 1.0 / (high - low);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      if (!inside(u, v)) continue;
      // Windowed attenuation t in [0, 1]; fluoroscopy shows 1 - t (bone dark).
      double t = std::clamp((l.at(u, v) - low) * scale, 0.0, 1.0);
      if (options.gamma != 1.0) t = std::pow(t, options.gamma);
      out.at(u, v) = static_cast<std::uint8_t>(std::lround(255.0 * (1.0 - t)));
    }
  }
  return out;
}

struct CpuDrrRenderer::Prepared {
  std::uint64_t serial = 0;
  double mu_water = 0;
  double air_threshold = 0;
  // mu per voxel (1/mm) on the grid padded with one zero voxel below and two
  // above each axis, so every bilinear read of a clipped ray is in bounds.
  Eigen::Vector3i padded;
  std::vector<float> mu;
  Eigen::Vector3i blocks;
  std::vector<std::uint8_t> occupied;  // per 8^3 block, dilated by one block
  Eigen::Affine3d padded_index_from_patient;

  bool Occupied(int bx, int by, int bz) const {
    return occupied[static_cast<std::size_t>(bx + blocks.x() * (by + blocks.y() * bz))] != 0;
  }
};

CpuDrrRenderer::CpuDrrRenderer() = default;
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
  p->mu.assign(pxy * static_cast<std::size_t>(p->padded.z()), 0.0f);
  p->blocks = (p->padded + Eigen::Vector3i::Constant(kBlock - 1)) / kBlock;
  std::vector<std::uint8_t> raw_occupied(
      static_cast<std::size_t>(p->blocks.x()) * p->blocks.y() * p->blocks.z(), 0);
  const auto mu_w = static_cast<float>(options.mu_water_per_mm);
  const auto air = static_cast<float>(options.air_threshold_hu);
  const std::vector<float>& hu = volume.hu();
  for (int k = 0; k < n.z(); ++k) {
    for (int j = 0; j < n.y(); ++j) {
      const std::size_t src = (static_cast<std::size_t>(k) * n.y() + j) * n.x();
      const std::size_t dst = (k + 1) * pxy + (j + 1) * px + 1;
      bool any = false;
      for (int i = 0; i < n.x(); ++i) {
        const float h = hu[src + i];
        const float mu = h < air ? 0.0f : std::max(0.0f, mu_w * (1.0f + h * 0.001f));
        p->mu[dst + i] = mu;
        if (mu > 0) {
          any = true;
          raw_occupied[static_cast<std::size_t>(
              (i + 1) / kBlock +
              p->blocks.x() * ((j + 1) / kBlock + p->blocks.y() * ((k + 1) / kBlock)))] = 1;
        }
      }
      (void)any;
    }
  }
  // A sample in block b reads voxels up to one beyond it, so a block counts as
  // occupied when it or its upper neighbours hold attenuation.
  p->occupied.assign(raw_occupied.size(), 0);
  const Eigen::Vector3i& b = p->blocks;
  for (int z = 0; z < b.z(); ++z) {
    for (int y = 0; y < b.y(); ++y) {
      for (int x = 0; x < b.x(); ++x) {
        std::uint8_t any = 0;
        for (int dz = 0; dz < 2 && z + dz < b.z(); ++dz) {
          for (int dy = 0; dy < 2 && y + dy < b.y(); ++dy) {
            for (int dx = 0; dx < 2 && x + dx < b.x(); ++dx) {
              any |= raw_occupied[static_cast<std::size_t>(x + dx +
                                                           b.x() * (y + dy + b.y() * (z + dz)))];
            }
          }
        }
        p->occupied[static_cast<std::size_t>(x + b.x() * (y + b.y() * z))] = any;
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

// Sum of bilinear samples at dominant-axis planes m0..m1 (inclusive). Written
// as a flat loop with a declared reduction so GCC vectorises it (gathers in
// the AVX2 clone, chosen at load time; scalar elsewhere).
__attribute__((target_clones("avx2", "default"))) float SumPlanes(
    const float* __restrict mu, int m0, int m1, float a_base, float a_slope, float b_base,
    float b_slope, int stride_k, int stride_a, int stride_b, float a_max, float b_max) {
  float sum = 0.0f;
#pragma omp simd reduction(+ : sum)
  for (int m = m0; m <= m1; ++m) {
    const float fm = static_cast<float>(m);
    const float fa = std::min(std::max(a_base + fm * a_slope, 0.0f), a_max);
    const float fb = std::min(std::max(b_base + fm * b_slope, 0.0f), b_max);
    const int ia = static_cast<int>(fa);
    const int ib = static_cast<int>(fb);
    const float wa = fa - static_cast<float>(ia);
    const float wb = fb - static_cast<float>(ib);
    const int idx = m * stride_k + ia * stride_a + ib * stride_b;
    const float v00 = mu[idx];
    const float v10 = mu[idx + stride_a];
    const float v01 = mu[idx + stride_b];
    const float v11 = mu[idx + stride_a + stride_b];
    const float lo = v00 + wa * (v10 - v00);
    const float hi = v01 + wa * (v11 - v01);
    sum += lo + wb * (hi - lo);
  }
  return sum;
}

}  // namespace

ImageF CpuDrrRenderer::LineIntegrals(const Volume& volume, const View& view,
                                     const DrrOptions& options) const {
  return LineIntegralsAtPitch(volume, view, options, 1);
}

ImageF CpuDrrRenderer::LineIntegralsAtPitch(const Volume& volume, const View& view,
                                            const DrrOptions& options, int pitch_px) const {
  STATION_CHECK(options.Validate().ok(), "CpuDrrRenderer: invalid options");
  STATION_CHECK(view.width > 0 && view.height > 0, "CpuDrrRenderer: empty view");
  STATION_CHECK(pitch_px >= 1 && pitch_px <= 16, "CpuDrrRenderer: pitch out of range");
  const std::shared_ptr<const Prepared> prepared = Prepare(volume, options);
  const Prepared& p = *prepared;
  // Rays go through the node pixels: every pitch-th pixel plus the last.
  auto nodes = [pitch_px](int size) {
    std::vector<int> at;
    for (int x = 0; x < size - 1; x += pitch_px) at.push_back(x);
    at.push_back(size - 1);
    return at;
  };
  const std::vector<int> node_u = nodes(view.width);
  const std::vector<int> node_v = nodes(view.height);
  ImageF out(static_cast<int>(node_u.size()), static_cast<int>(node_v.size()), 0.0f);

  // Rays from P alone: source c = -M^-1 p4, direction of pixel (u, v) is
  // M^-1 (u, v, 1) (Hartley & Zisserman eq. 6.14), oriented towards depth > 0.
  const Eigen::Matrix3d m_inv = view.P.leftCols<3>().inverse();
  const Eigen::Vector3d source = SourceOf(view.P);
  const Eigen::Vector3d principal = view.P.row(2).head<3>().transpose();  // depth direction
  const Eigen::Matrix3d index_linear = p.padded_index_from_patient.linear();
  const Eigen::Vector3d source_index = p.padded_index_from_patient * source;
  const int strides[3] = {1, p.padded.x(), p.padded.x() * p.padded.y()};
  const double box_max[3] = {p.padded.x() - 2.0, p.padded.y() - 2.0, p.padded.z() - 2.0};

  auto render_row = [&](int row) {
    const int v = node_v[static_cast<std::size_t>(row)];
    for (int column = 0; column < out.width; ++column) {
      const int u = node_u[static_cast<std::size_t>(column)];
      Eigen::Vector3d dir = m_inv * Eigen::Vector3d(u, v, 1.0);
      if (dir.dot(principal) < 0) dir = -dir;
      dir.normalize();
      const Eigen::Vector3d d = index_linear * dir;  // index units per mm
      // Slab clipping against the padded box [0, n + 1] (Kay & Kajiya 1986).
      double t0 = 0.0;
      double t1 = std::numeric_limits<double>::infinity();
      for (int a = 0; a < 3; ++a) {
        if (std::abs(d[a]) < 1e-12) {
          if (source_index[a] < 0 || source_index[a] > box_max[a]) t1 = -1;
          continue;
        }
        double ta = (0.0 - source_index[a]) / d[a];
        double tb = (box_max[a] - source_index[a]) / d[a];
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
      }
      if (!(t1 > t0)) continue;
      int k = 0;
      d.cwiseAbs().maxCoeff(&k);
      const int a = (k + 1) % 3;
      const int b = (k + 2) % 3;
      const double ck0 = source_index[k] + t0 * d[k];
      const double ck1 = source_index[k] + t1 * d[k];
      const int m_lo = static_cast<int>(std::ceil(std::min(ck0, ck1) - 1e-9));
      const int m_hi =
          std::min(static_cast<int>(std::floor(std::max(ck0, ck1) + 1e-9)), p.padded[k] - 2);
      if (m_hi < m_lo) continue;
      // Along the ray, coordinate a = a_base + m * a_slope at plane m.
      const double a_slope = d[a] / d[k];
      const double b_slope = d[b] / d[k];
      const double a_base = source_index[a] - source_index[k] * a_slope;
      const double b_base = source_index[b] - source_index[k] * b_slope;
      const double step_mm = 1.0 / std::abs(d[k]);  // path length between planes
      auto block_of = [&](int axis, int mm) {
        double c;
        if (axis == k)
          c = mm;
        else if (axis == a)
          c = a_base + mm * a_slope;
        else
          c = b_base + mm * b_slope;
        return std::clamp(static_cast<int>(std::floor(c)) / kBlock, 0, p.blocks[axis] - 1);
      };
      // Walk block-aligned chunks along k; sum runs of occupied chunks.
      double sum = 0.0;
      int run_start = -1;
      for (int c = m_lo; c <= m_hi;) {
        const int next = std::min((c / kBlock + 1) * kBlock, m_hi + 1);
        bool occupied = false;
        const int bk = c / kBlock;
        const int a0 = block_of(a, c), a1 = block_of(a, next - 1);
        const int b0 = block_of(b, c), b1 = block_of(b, next - 1);
        for (int ba = std::min(a0, a1); ba <= std::max(a0, a1) && !occupied; ++ba) {
          for (int bb = std::min(b0, b1); bb <= std::max(b0, b1) && !occupied; ++bb) {
            int idx[3];
            idx[k] = bk;
            idx[a] = ba;
            idx[b] = bb;
            occupied = p.Occupied(idx[0], idx[1], idx[2]);
          }
        }
        if (occupied && run_start < 0) run_start = c;
        if (!occupied && run_start >= 0) {
          sum +=
              SumPlanes(p.mu.data(), run_start, c - 1, static_cast<float>(a_base),
                        static_cast<float>(a_slope), static_cast<float>(b_base),
                        static_cast<float>(b_slope), strides[k], strides[a], strides[b],
                        static_cast<float>(p.padded[a] - 2), static_cast<float>(p.padded[b] - 2));
          run_start = -1;
        }
        c = next;
      }
      if (run_start >= 0) {
        sum += SumPlanes(p.mu.data(), run_start, m_hi, static_cast<float>(a_base),
                         static_cast<float>(a_slope), static_cast<float>(b_base),
                         static_cast<float>(b_slope), strides[k], strides[a], strides[b],
                         static_cast<float>(p.padded[a] - 2), static_cast<float>(p.padded[b] - 2));
      }
      out.at(column, row) = static_cast<float>(sum * step_mm);
    }
  };

  int threads = options.threads > 0
                    ? options.threads
                    : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::min(threads, out.height);
  std::atomic<int> next_row{0};
  auto worker = [&] {
    for (int v = next_row.fetch_add(1); v < out.height; v = next_row.fetch_add(1)) render_row(v);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& thread : pool) thread.join();
  if (pitch_px == 1) return out;

  // Bilinear interpolation between the node rays.
  ImageF full(view.width, view.height, 0.0f);
  std::vector<int> cell_u(static_cast<std::size_t>(view.width));
  std::vector<float> weight_u(static_cast<std::size_t>(view.width));
  for (int u = 0; u < view.width; ++u) {
    const int c = std::min(u / pitch_px, out.width - 2);
    cell_u[static_cast<std::size_t>(u)] = c;
    weight_u[static_cast<std::size_t>(u)] =
        static_cast<float>(u - node_u[static_cast<std::size_t>(c)]) /
        static_cast<float>(node_u[static_cast<std::size_t>(c) + 1] -
                           node_u[static_cast<std::size_t>(c)]);
  }
  for (int v = 0; v < view.height; ++v) {
    const int r = std::min(v / pitch_px, out.height - 2);
    const float wv = static_cast<float>(v - node_v[static_cast<std::size_t>(r)]) /
                     static_cast<float>(node_v[static_cast<std::size_t>(r) + 1] -
                                        node_v[static_cast<std::size_t>(r)]);
    for (int u = 0; u < view.width; ++u) {
      const int c = cell_u[static_cast<std::size_t>(u)];
      const float wu = weight_u[static_cast<std::size_t>(u)];
      const float top = out.at(c, r) + wu * (out.at(c + 1, r) - out.at(c, r));
      const float bottom = out.at(c, r + 1) + wu * (out.at(c + 1, r + 1) - out.at(c, r + 1));
      full.at(u, v) = top + wv * (bottom - top);
    }
  }
  return full;
}

}  // namespace station::ct
