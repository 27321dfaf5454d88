// Run-length connected components on a lookup-table labelling, shape filters
// and edge-coverage-weighted centroids.
#include "pi-agent/segmenter.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <numeric>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

namespace station::agent {
namespace {

// A horizontal run of equally labelled samples. Coordinates are sample
// indices of the pass that found it (pixels when the step is 1).
struct Run {
  int y = 0, x0 = 0, x1 = 0;
  uint8_t label = 0;
  int parent = 0;
};

int FindRoot(std::vector<Run>& runs, int i) {
  while (runs[i].parent != i) {
    runs[i].parent = runs[runs[i].parent].parent;  // path halving
    i = runs[i].parent;
  }
  return i;
}

void Unite(std::vector<Run>& runs, int a, int b) {
  a = FindRoot(runs, a);
  b = FindRoot(runs, b);
  if (a == b) return;
  if (a < b) std::swap(a, b);
  runs[a].parent = b;
}

constexpr int kBlock = 16;  // pixels per dark-skip block (48 bytes)

// Every marker needs V = max(B, G, R) >= v_min. The table classifies a
// pixel by its cell's representative colour, whose channels exceed the
// pixel's by at most 2, so a pixel whose channels are all below
// min(v_min) - 2 is background in the table too: skipping it changes
// nothing. 0 disables skipping (some marker accepts V near 0).
int DarkSkipThreshold(const MarkerConfig& config) {
  int v_min = 255;
  for (const auto& m : config.markers) v_min = std::min(v_min, m.v_min);
  return v_min > 8 ? v_min - 2 : 0;
}

// True when all 48 bytes (16 BGR pixels) at p are below `below`.
bool IsDarkBlock(const uint8_t* p, int below) {
#if CV_SIMD128
  const cv::v_uint8x16 a = cv::v_load(p), b = cv::v_load(p + 16), c = cv::v_load(p + 32);
  const cv::v_uint8x16 m = cv::v_max(cv::v_max(a, b), c);
  return cv::v_check_all(m < cv::v_setall_u8(static_cast<uint8_t>(below)));
#else
  for (int k = 0; k < 3 * kBlock; ++k) {
    if (p[k] >= below) return false;
  }
  return true;
#endif
}

// A connected component of samples (8-connectivity), in pixel coordinates.
struct Component {
  uint8_t label = 0;
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // inclusive pixel bounds of the samples
  double n = 0;                        // samples
  std::vector<int> runs;
};

// Labels the samples (x0 + i*step, y0 + j*step) inside `roi` and returns their
// 8-connected components. With only_label != 0 other labels count as
// background. Runs are returned so that a component's pixels can be listed.
std::vector<Component> FindComponents(const cv::Mat& bgr, const ColorLut& lut, const cv::Rect& roi,
                                      int step, uint8_t only_label, std::vector<Run>* runs_out) {
  std::vector<Run>& runs = *runs_out;
  const int skip_below = DarkSkipThreshold(lut.config());
  runs.clear();
  const uint8_t* table = lut.data();
  int prev_begin = 0, prev_end = 0;
  const int cols = (roi.width + step - 1) / step;
  const int rows = (roi.height + step - 1) / step;
  for (int j = 0; j < rows; ++j) {
    const uint8_t* row = bgr.ptr<uint8_t>(roi.y + j * step) + 3 * roi.x;
    const int row_begin = static_cast<int>(runs.size());
    uint8_t current = 0;
    int start = 0;
    // Blocks of 16 pixels whose every byte is below skip_below hold no
    // marker pixel (see DarkSkipThreshold) and are passed over with three
    // vector loads instead of 16 / step table lookups.
    for (int block = 0; block < roi.width; block += kBlock) {
      const int block_end = std::min(block + kBlock, roi.width);
      const int i_begin = (block + step - 1) / step, i_end = (block_end + step - 1) / step;
      if (skip_below > 0 && block_end - block == kBlock &&
          IsDarkBlock(row + 3 * block, skip_below)) {
        if (current != 0)
          runs.push_back({j, start, i_begin - 1, current, static_cast<int>(runs.size())});
        current = 0;
        continue;
      }
      for (int i = i_begin; i < i_end; ++i) {
        const uint8_t* p = row + 3 * i * step;
        uint8_t l = table[ColorLut::Index(p[0], p[1], p[2])];
        if (only_label != 0 && l != only_label) l = 0;
        if (l != current) {
          if (current != 0)
            runs.push_back({j, start, i - 1, current, static_cast<int>(runs.size())});
          current = l;
          start = i;
        }
      }
    }
    if (current != 0) runs.push_back({j, start, cols - 1, current, static_cast<int>(runs.size())});
    const int row_end = static_cast<int>(runs.size());
    // Join with the previous row: runs touch (8-connectivity) when their
    // column ranges overlap after widening by one.
    int p = prev_begin;
    for (int c = row_begin; c < row_end; ++c) {
      while (p < prev_end && runs[p].x1 < runs[c].x0 - 1) ++p;
      for (int q = p; q < prev_end && runs[q].x0 <= runs[c].x1 + 1; ++q) {
        if (runs[q].label == runs[c].label) Unite(runs, q, c);
      }
    }
    prev_begin = row_begin;
    prev_end = row_end;
  }
  std::vector<int> index_of_root(runs.size(), -1);
  std::vector<Component> components;
  for (int r = 0; r < static_cast<int>(runs.size()); ++r) {
    const int root = FindRoot(runs, r);
    int& idx = index_of_root[root];
    const Run& run = runs[r];
    const int px0 = roi.x + run.x0 * step, px1 = roi.x + run.x1 * step, py = roi.y + run.y * step;
    if (idx < 0) {
      idx = static_cast<int>(components.size());
      components.push_back({run.label, px0, py, px1, py, 0, {}});
    }
    Component& c = components[idx];
    c.x0 = std::min(c.x0, px0);
    c.x1 = std::max(c.x1, px1);
    c.y0 = std::min(c.y0, py);
    c.y1 = std::max(c.y1, py);
    c.n += run.x1 - run.x0 + 1;
    c.runs.push_back(r);
  }
  return components;
}

// Merges overlapping rectangles until none overlap.
void MergeOverlapping(std::vector<cv::Rect>& rects) {
  bool merged = true;
  while (merged) {
    merged = false;
    for (size_t i = 0; i < rects.size() && !merged; ++i) {
      for (size_t k = i + 1; k < rects.size(); ++k) {
        if ((rects[i] & rects[k]).area() > 0) {
          rects[i] |= rects[k];
          rects.erase(rects.begin() + static_cast<std::ptrdiff_t>(k));
          merged = true;
          break;
        }
      }
    }
  }
}

// What measuring one full-resolution component works on: the blob's window
// (the blob plus a margin, clipped to the image), its mask, the moments of
// its pixels and, for the centroid, per-pixel chroma and edge classes.
struct MeasureState {
  MeasureState(const cv::Mat& image, const ColorLut& table, const Component& component)
      : bgr(image), lut(table), c(component) {}

  const cv::Mat& bgr;
  const ColorLut& lut;
  const Component& c;
  cv::Rect win;
  cv::Mat mask;                      // 1 on the component's pixels, CV_8U over win
  double n = 0;                      // pixels
  double mx = 0, my = 0;             // mean pixel centre
  double cxx = 0, cyy = 0, cxy = 0;  // covariance of the region
  double l1 = 0, l2 = 0;             // its eigenvalues, l1 >= l2 > 0
  double ixx = 0, iyy = 0, ixy = 0;  // its inverse
  cv::Mat chroma;                    // max - min of BGR, CV_32F over win
  cv::Mat cls;                       // 0 background, 1 edge band, 2 interior, CV_8U over win

  bool InMask(int x, int y) const {
    return x >= 0 && y >= 0 && x < win.width && y < win.height && mask.at<uint8_t>(y, x) != 0;
  }
  // Squared Mahalanobis distance of pixel (x, y) of the window from the mean.
  double Mahalanobis2(int x, int y) const {
    const double dx = win.x + x - mx, dy = win.y + y - my;
    return dx * dx * ixx + 2.0 * dx * dy * ixy + dy * dy * iyy;
  }
};

// Fills the window's mask from the runs and the region's mean and covariance.
void MaskAndMoments(const std::vector<Run>& runs, const cv::Rect& fine_roi, int margin_px,
                    MeasureState& s) {
  const Component& c = s.c;
  const int m = margin_px;
  s.win = cv::Rect(c.x0 - m, c.y0 - m, c.x1 - c.x0 + 1 + 2 * m, c.y1 - c.y0 + 1 + 2 * m) &
          cv::Rect(0, 0, s.bgr.cols, s.bgr.rows);
  s.mask = cv::Mat(s.win.size(), CV_8U, cv::Scalar(0));
  double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  for (int r : c.runs) {
    const Run& run = runs[r];
    const int y = fine_roi.y + run.y, x0 = fine_roi.x + run.x0, x1 = fine_roi.x + run.x1;
    std::memset(s.mask.ptr<uint8_t>(y - s.win.y) + (x0 - s.win.x), 1,
                static_cast<size_t>(x1 - x0 + 1));
    // Closed-form sums over x0..x1 of 1, x, x^2 (moments from run-lengths).
    const double n = x1 - x0 + 1;
    const double s1 = n * (x0 + x1) / 2.0;
    const auto sq = [](double k) { return k * (k + 1) * (2 * k + 1) / 6.0; };
    const double s2 = sq(x1) - sq(x0 - 1.0);
    sx += s1;
    sy += n * y;
    sxx += s2;
    syy += n * y * y;
    sxy += s1 * y;
  }
  const double n = c.n;
  s.n = n;
  s.mx = sx / n;
  s.my = sy / n;
  // Covariance of the region: pixel-centre sums plus 1/12 per axis, the
  // variance of a unit pixel square (midpoint rule), so a digital disc of
  // radius r gives r^2/4 as the continuous disc does.
  s.cxx = sxx / n - s.mx * s.mx + 1.0 / 12.0;
  s.cyy = syy / n - s.my * s.my + 1.0 / 12.0;
  s.cxy = sxy / n - s.mx * s.my;
  const double half_tr = (s.cxx + s.cyy) / 2.0;
  const double disc =
      std::sqrt(std::max(0.0, (s.cxx - s.cyy) * (s.cxx - s.cyy) / 4.0 + s.cxy * s.cxy));
  s.l1 = half_tr + disc;
  s.l2 = std::max(half_tr - disc, 1e-12);
  const double det = s.cxx * s.cyy - s.cxy * s.cxy;
  s.ixx = s.cyy / det;
  s.iyy = s.cxx / det;
  s.ixy = -s.cxy / det;
}

// Circularity: a filled ellipse with semi-axes a, b has covariance
// eigenvalues a^2/4, b^2/4, so the ellipse with the blob's moments is
// d^T C^-1 d <= 4. Counting pixels in exactly one of blob and ellipse
// measures how far the blob is from an ellipse (a bite, a notch, a bar's
// corners), independently of size.
double Circularity(const MeasureState& s) {
  int mismatch = 0;
  for (int y = 0; y < s.win.height; ++y) {
    const uint8_t* mr = s.mask.ptr<uint8_t>(y);
    for (int x = 0; x < s.win.width; ++x) {
      const bool in_ellipse = s.Mahalanobis2(x, y) <= 4.0;
      mismatch += (in_ellipse != (mr[x] != 0)) ? 1 : 0;
    }
  }
  return std::max(0.0, 1.0 - mismatch / s.n);
}

// Edge deviation: boundary pixels of an ellipse all lie at Mahalanobis
// radius ~1 (half-pixel digitisation aside); a bite, notch or corner puts
// some well inside or outside. Measured in pixels along the equivalent
// radius 2 (l1 l2)^(1/4), because the centroid error a bite causes grows
// with its depth in pixels, whatever the marker's size.
double EdgeErrorPx(const MeasureState& s) {
  const cv::Rect& win = s.win;
  double rho_sum = 0;
  std::vector<double> rho;
  for (int y = 0; y < win.height; ++y) {
    const uint8_t* mr = s.mask.ptr<uint8_t>(y);
    const uint8_t* up = y > 0 ? s.mask.ptr<uint8_t>(y - 1) : nullptr;
    const uint8_t* down = y + 1 < win.height ? s.mask.ptr<uint8_t>(y + 1) : nullptr;
    for (int x = 0; x < win.width; ++x) {
      if (mr[x] == 0) continue;
      const bool boundary = x == 0 || x + 1 == win.width || mr[x - 1] == 0 || mr[x + 1] == 0 ||
                            up == nullptr || down == nullptr || up[x] == 0 || down[x] == 0;
      if (!boundary) continue;
      rho.push_back(std::sqrt(s.Mahalanobis2(x, y)) / 2.0);
      rho_sum += rho.back();
    }
  }
  const double rho_mean = rho.empty() ? 0.0 : rho_sum / static_cast<double>(rho.size());
  const double radius_eq = 2.0 * std::pow(s.l1 * s.l2, 0.25);
  double max_dev = 0;
  for (double r : rho) max_dev = std::max(max_dev, std::abs(r - rho_mean));
  return max_dev * radius_eq;
}

// Chroma (max - min of BGR) of every pixel of the window.
void ComputeChroma(MeasureState& s) {
  s.chroma = cv::Mat(s.win.size(), CV_32F);
  for (int y = 0; y < s.win.height; ++y) {
    const uint8_t* p = s.bgr.ptr<uint8_t>(s.win.y + y) + 3 * s.win.x;
    float* q = s.chroma.ptr<float>(y);
    for (int x = 0; x < s.win.width; ++x, p += 3) {
      q[x] = static_cast<float>(std::max({p[0], p[1], p[2]}) - std::min({p[0], p[1], p[2]}));
    }
  }
}

// Mean chroma of the blob's interior and of the window's background.
struct ChromaLevels {
  double q_bg = 0;       // background pixels (no marker's colour, not near the blob)
  double q_fg_blob = 0;  // interior pixels, or the blob's largest chroma when it has none
};

// Classifies the window's pixels (background, edge band, interior) into
// s.cls and measures the chroma levels the edge weights interpolate between.
ChromaLevels ClassifyPixels(MeasureState& s) {
  const cv::Rect& win = s.win;
  s.cls = cv::Mat(win.size(), CV_8U, cv::Scalar(0));
  double interior_sum = 0, interior_n = 0, max_chroma = 0;
  for (int y = 0; y < win.height; ++y) {
    for (int x = 0; x < win.width; ++x) {
      const bool inside = s.InMask(x, y);
      if (inside) max_chroma = std::max(max_chroma, static_cast<double>(s.chroma.at<float>(y, x)));
      if (inside && s.InMask(x - 1, y) && s.InMask(x + 1, y) && s.InMask(x, y - 1) &&
          s.InMask(x, y + 1)) {
        s.cls.at<uint8_t>(y, x) = 2;
        interior_sum += s.chroma.at<float>(y, x);
        interior_n += 1;
        continue;
      }
      bool near = inside;
      for (int dy = -1; dy <= 1 && !near; ++dy) {
        for (int dx = -1; dx <= 1 && !near; ++dx) near = s.InMask(x + dx, y + dy);
      }
      if (near) s.cls.at<uint8_t>(y, x) = 1;
    }
  }
  double bg_sum = 0, bg_n = 0;
  for (int y = 0; y < win.height; ++y) {
    const uint8_t* p = s.bgr.ptr<uint8_t>(win.y + y) + 3 * win.x;
    for (int x = 0; x < win.width; ++x, p += 3) {
      if (s.cls.at<uint8_t>(y, x) == 0 && s.lut.Label(p[0], p[1], p[2]) == 0) {
        bg_sum += s.chroma.at<float>(y, x);
        bg_n += 1;
      }
    }
  }
  ChromaLevels levels;
  levels.q_bg = bg_n > 0 ? bg_sum / bg_n : 0.0;
  levels.q_fg_blob = interior_n > 0 ? interior_sum / interior_n : max_chroma;
  return levels;
}

// Coverage of edge-band pixel (x, y): its chroma between the background's
// and that of the interior pixels in its 3x3, else 5x5 neighbourhood.
double EdgeCoverage(const MeasureState& s, const ChromaLevels& levels, int x, int y) {
  double ref = 0, ref_n = 0;
  for (int radius = 1; radius <= 2 && ref_n == 0; ++radius) {
    for (int dy = -radius; dy <= radius; ++dy) {
      for (int dx = -radius; dx <= radius; ++dx) {
        const int xx = x + dx, yy = y + dy;
        if (xx >= 0 && yy >= 0 && xx < s.win.width && yy < s.win.height &&
            s.cls.at<uint8_t>(yy, xx) == 2) {
          ref += s.chroma.at<float>(yy, xx);
          ref_n += 1;
        }
      }
    }
  }
  const double q_fg = ref_n > 0 ? ref / ref_n : levels.q_fg_blob;
  const double q_bg = levels.q_bg;
  if (q_fg - q_bg < 1.0) return s.InMask(x, y) ? 1.0 : 0.0;
  return std::clamp((s.chroma.at<float>(y, x) - q_bg) / (q_fg - q_bg), 0.0, 1.0);
}

// Sub-pixel centroid: the centre of the marker's silhouette is the
// coverage-weighted mean of pixel centres. Inside the blob a pixel is
// fully covered; at the edge, with a dark background, the pixel is a blend
// alpha * marker + (1 - alpha) * background, and chroma (max - min of BGR)
// is linear in alpha when the background is grey. Shading (which scales
// marker chroma) cancels by comparing with nearby interior pixels. Sets
// the blob's area_px, u and v.
void CoverageCentroid(const MeasureState& s, const ChromaLevels& levels, Blob& blob) {
  const cv::Rect& win = s.win;
  double w_sum = 0, wx = 0, wy = 0;
  for (int y = 0; y < win.height; ++y) {
    const uint8_t* p = s.bgr.ptr<uint8_t>(win.y + y) + 3 * win.x;
    for (int x = 0; x < win.width; ++x, p += 3) {
      const uint8_t k = s.cls.at<uint8_t>(y, x);
      if (k == 0) continue;
      double w = 1.0;
      if (k == 1) {
        const uint8_t label = s.lut.Label(p[0], p[1], p[2]);
        if (label != 0 && label != s.c.label) continue;  // another marker's pixel
        w = EdgeCoverage(s, levels, x, y);
      }
      w_sum += w;
      wx += w * (win.x + x);
      wy += w * (win.y + y);
    }
  }
  blob.area_px = w_sum;
  if (w_sum > 0) {
    blob.u = wx / w_sum;
    blob.v = wy / w_sum;
  } else {
    blob.u = s.mx;
    blob.v = s.my;
  }
}

// The marker's area and shape limits, in order: the first one a blob fails
// names its verdict.
BlobVerdict ShapeVerdict(const Blob& blob, const MarkerSpec& spec, const Component& c,
                         const cv::Size& image) {
  const bool clipped =
      c.x0 == 0 || c.y0 == 0 || c.x1 == image.width - 1 || c.y1 == image.height - 1;
  // Partly outside the image: its centroid would be biased.
  if (clipped) return BlobVerdict::kClipped;
  if (c.n < spec.min_area_px) return BlobVerdict::kTooSmall;
  if (c.n > spec.max_area_px) return BlobVerdict::kTooLarge;
  if (blob.aspect < spec.min_aspect) return BlobVerdict::kElongated;
  if (blob.circularity < spec.min_circularity || blob.edge_error_px > spec.max_edge_error_px) {
    return BlobVerdict::kNotRound;
  }
  return BlobVerdict::kAccepted;
}

// Shape and centroid of one full-resolution component.
Blob Measure(const cv::Mat& bgr, const ColorLut& lut, const Component& c,
             const std::vector<Run>& runs, const cv::Rect& fine_roi,
             const SegmentOptions& options) {
  const MarkerSpec& spec = lut.config().markers[c.label - 1];
  Blob blob;
  blob.id = spec.id;
  blob.bbox = cv::Rect(c.x0, c.y0, c.x1 - c.x0 + 1, c.y1 - c.y0 + 1);
  blob.pixel_count = c.n;

  MeasureState s(bgr, lut, c);
  MaskAndMoments(runs, fine_roi, options.margin_px, s);
  blob.aspect = std::sqrt(s.l2 / s.l1);
  blob.circularity = Circularity(s);
  blob.edge_error_px = EdgeErrorPx(s);
  ComputeChroma(s);
  const ChromaLevels levels = ClassifyPixels(s);
  CoverageCentroid(s, levels, blob);
  blob.verdict = ShapeVerdict(blob, spec, c, bgr.size());
  return blob;
}

}  // namespace

core::Status SegmentOptions::Validate() const {
  if (coarse_step < 1 || coarse_step > 8)
    return core::Fail("segment options: coarse_step must be 1..8");
  if (!(ambiguity_ratio > 0.0 && ambiguity_ratio <= 1.0)) {
    return core::Fail("segment options: ambiguity_ratio must be in (0, 1]");
  }
  if (margin_px < 2 || margin_px > 16)
    return core::Fail("segment options: margin_px must be 2..16");
  return core::OkStatus();
}

const char* ToString(BlobVerdict verdict) {
  // A switch, not a table: -Wswitch names a verdict added without a name.
  switch (verdict) {
    case BlobVerdict::kAccepted:
      return "accepted";
    case BlobVerdict::kTooSmall:
      return "too small";
    case BlobVerdict::kTooLarge:
      return "too large";
    case BlobVerdict::kNotRound:
      return "not round";
    case BlobVerdict::kElongated:
      return "elongated";
    case BlobVerdict::kAmbiguous:
      return "ambiguous";
    case BlobVerdict::kOutranked:
      return "outranked";
    case BlobVerdict::kClipped:
      return "clipped";
  }
  return "?";
}

Segmentation SegmentFrame(const cv::Mat& bgr, const ColorLut& lut, const SegmentOptions& options) {
  STATION_CHECK(bgr.type() == CV_8UC3, "SegmentFrame needs an 8-bit BGR image");
  Segmentation out;
  if (bgr.empty()) return out;
  const cv::Rect image(0, 0, bgr.cols, bgr.rows);
  const int step = options.coarse_step;
  std::vector<Run> runs;
  const size_t n_labels = lut.config().markers.size();

  // Fine windows per label: the whole image at step 1, else each coarse
  // component grown by one step plus the edge margin.
  std::vector<std::vector<cv::Rect>> windows(n_labels + 1);
  if (step == 1) {
    windows[0].push_back(image);
  } else {
    for (const Component& c : FindComponents(bgr, lut, image, step, 0, &runs)) {
      const int grow = step + options.margin_px;
      windows[c.label].push_back(cv::Rect(cv::Point(c.x0 - grow, c.y0 - grow),
                                          cv::Point(c.x1 + grow + 1, c.y1 + grow + 1)) &
                                 image);
    }
    for (auto& w : windows) MergeOverlapping(w);
  }

  std::vector<std::vector<Blob>> by_label(n_labels + 1);
  for (size_t label = 0; label <= n_labels; ++label) {
    for (const cv::Rect& roi : windows[label]) {
      const auto components = FindComponents(bgr, lut, roi, 1, static_cast<uint8_t>(label), &runs);
      for (const Component& c : components) {
        const MarkerSpec& spec = lut.config().markers[c.label - 1];
        // Specks far below min_area are noise; skip them before measuring.
        if (c.n * 4.0 < spec.min_area_px) continue;
        by_label[c.label].push_back(Measure(bgr, lut, c, runs, roi, options));
      }
    }
  }

  // Per marker: the best plausible blob, unless a second one nearly as big
  // is also plausible (a duplicate or a reflection): then report nothing.
  for (size_t label = 1; label <= n_labels; ++label) {
    auto& blobs = by_label[label];
    std::vector<Blob*> plausible;
    for (Blob& b : blobs) {
      if (b.verdict == BlobVerdict::kAccepted) plausible.push_back(&b);
    }
    std::sort(plausible.begin(), plausible.end(), [](const Blob* a, const Blob* b) {
      return a->pixel_count * a->circularity > b->pixel_count * b->circularity;
    });
    if (plausible.size() >= 2 &&
        plausible[1]->pixel_count >= options.ambiguity_ratio * plausible[0]->pixel_count) {
      for (Blob* b : plausible) b->verdict = BlobVerdict::kAmbiguous;
    } else if (!plausible.empty()) {
      for (size_t i = 1; i < plausible.size(); ++i) plausible[i]->verdict = BlobVerdict::kOutranked;
      const Blob& best = *plausible[0];
      out.markers.push_back({best.id, best.u, best.v, best.area_px});
    }
    for (Blob& b : blobs) out.blobs.push_back(b);
  }
  std::sort(out.markers.begin(), out.markers.end(),
            [](const core::MarkerObservation& a, const core::MarkerObservation& b) {
              return a.id < b.id;
            });
  return out;
}

Segmenter::Segmenter(const MarkerConfig& config, SegmentOptions options)
    : options_(options), lut_(std::make_shared<const ColorLut>(config)) {
  // Options are validated where they enter (RunAgent); a bad set here is a bug.
  const core::Status valid = options_.Validate();
  STATION_CHECK(valid.ok(), "Segmenter: " + valid.error().message);
}

std::shared_ptr<const ColorLut> Segmenter::Current() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return lut_;
}

Segmentation Segmenter::Segment(const cv::Mat& bgr) const {
  return SegmentFrame(bgr, *Current(), options_);
}

core::Status Segmenter::UpdateConfig(const MarkerConfig& config) {
  STATION_RETURN_IF_ERROR(config.Validate());
  auto lut = std::make_shared<const ColorLut>(config);
  std::lock_guard<std::mutex> lock(mutex_);
  lut_ = std::move(lut);
  return core::OkStatus();
}

MarkerConfig Segmenter::config() const { return Current()->config(); }

cv::Mat DrawSegmentation(const cv::Mat& bgr, const Segmentation& segmentation,
                         const MarkerConfig& config) {
  cv::Mat out = bgr.clone();
  for (const Blob& b : segmentation.blobs) {
    const MarkerSpec* spec = config.Find(b.id);
    const std::string name = spec ? spec->name : std::to_string(b.id);
    if (b.verdict == BlobVerdict::kAccepted) {
      const double r = std::sqrt(b.area_px / CV_PI);
      cv::circle(out, cv::Point(cvRound(b.u), cvRound(b.v)), cvRound(r) + 3, cv::Scalar(0, 255, 0),
                 1, cv::LINE_AA);
      cv::drawMarker(out, cv::Point(cvRound(b.u), cvRound(b.v)), cv::Scalar(0, 255, 0),
                     cv::MARKER_CROSS, 6);
      cv::putText(out, "#" + std::to_string(b.id) + " " + name, b.bbox.br() + cv::Point(2, 0),
                  cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 255, 0), 1, cv::LINE_AA);
    } else if (b.pixel_count >= (spec ? spec->min_area_px : 0)) {
      cv::rectangle(out, b.bbox, cv::Scalar(0, 0, 255), 1);
      cv::putText(out, "#" + std::to_string(b.id) + " " + ToString(b.verdict),
                  b.bbox.br() + cv::Point(2, 0), cv::FONT_HERSHEY_SIMPLEX, 0.35,
                  cv::Scalar(0, 0, 255), 1, cv::LINE_AA);
    }
  }
  return out;
}

}  // namespace station::agent
