// Run-length connected components on a lookup-table labelling, a cheap
// shape gate on the coarse samples, a brightness split for markers touching
// a darker region of their hue, shape filters, a quality score and
// edge-coverage-weighted centroids.
#include "pi-agent/segmenter.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <functional>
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
  int next = -1;  // the component's next run, in row order (CollectComponents)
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

// The largest of the 48 bytes (16 BGR pixels) at p: no pixel's V exceeds it.
uint8_t BlockMax(const uint8_t* p) {
#if CV_SIMD128
  const cv::v_uint8x16 a = cv::v_load(p), b = cv::v_load(p + 16), c = cv::v_load(p + 32);
  return cv::v_reduce_max(cv::v_max(cv::v_max(a, b), c));
#else
  return *std::max_element(p, p + 3 * kBlock);
#endif
}

int ValueOf(const uint8_t* p) { return std::max({p[0], p[1], p[2]}); }

// A connected component of samples (8-connectivity), in pixel coordinates.
// Its runs are a list through Run::next (RunsOf walks it): a photograph's
// thousands of components would each allocate a vector otherwise.
struct Component {
  uint8_t label = 0;
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // inclusive pixel bounds of the samples
  double n = 0;                        // samples
  int first_run = -1, last_run = -1;
};

// The indices of component c's runs, in row order: `for (int r : RunsOf(c, runs))`.
class RunsOf {
 public:
  RunsOf(const Component& c, const std::vector<Run>& runs) : first_(c.first_run), runs_(runs) {}
  struct Iterator {
    int r;
    const std::vector<Run>* runs;
    int operator*() const { return r; }
    Iterator& operator++() {
      r = (*runs)[static_cast<size_t>(r)].next;
      return *this;
    }
    bool operator!=(const Iterator& o) const { return r != o.r; }
  };
  Iterator begin() const { return {first_, &runs_}; }
  Iterator end() const { return {-1, &runs_}; }

 private:
  int first_;
  const std::vector<Run>& runs_;
};

struct BlockMaxima;

// What one labelling pass looks at: the samples (x0 + i*step, y0 + j*step)
// of `roi`; with only_label != 0 other labels count as background, and with
// v_floor > 0 so do samples darker than V = v_floor.
struct Pass {
  cv::Rect roi;
  int step = 1;
  uint8_t only_label = 0;
  int v_floor = 0;
  // Where the coarse pass keeps each block's brightest byte, for later
  // questions about its samples' brightness (null: none kept).
  BlockMaxima* maxima = nullptr;
};

// The brightest byte of each 16-pixel block of a pass's sample rows that
// holds a run (a block not tested whole reads 255): whether a region's
// samples reach a brightness is then read from one byte a block, not from
// the frame's 48, which a large region of marker colour has long pushed
// out of the cache. Blocks without runs are never written or read.
struct BlockMaxima {
  int blocks_per_row = 0;
  std::vector<uint8_t> max;
  std::vector<int> first_sample;  // of each block, and one past the row's last

  void Reset(const Pass& pass) {
    blocks_per_row = (pass.roi.width + kBlock - 1) / kBlock;
    const int rows = (pass.roi.height + pass.step - 1) / pass.step;
    max.resize(static_cast<size_t>(blocks_per_row) * static_cast<size_t>(rows));
    first_sample.resize(static_cast<size_t>(blocks_per_row) + 1);
    for (int b = 0; b <= blocks_per_row; ++b)
      first_sample[static_cast<size_t>(b)] = (b * kBlock + pass.step - 1) / pass.step;
  }
  uint8_t* Row(int j) { return max.data() + static_cast<ptrdiff_t>(j) * blocks_per_row; }
  const uint8_t* Row(int j) const {
    return max.data() + static_cast<ptrdiff_t>(j) * blocks_per_row;
  }
};

// Appends the runs of sample row j of the pass. kFiltered: the pass has
// only_label or v_floor (the coarse pass has neither, and its per-sample
// loop is the frame's hottest: the tests are compiled out of it).
template <bool kFiltered>
void RowRuns(const cv::Mat& bgr, const ColorLut& lut, const Pass& pass, int j, int skip_below,
             std::vector<Run>& runs) {
  const int step = pass.step, width = pass.roi.width;
  const uint8_t* row = bgr.ptr<uint8_t>(pass.roi.y + j * step) + 3 * pass.roi.x;
  const uint8_t* table = lut.data();
  const int cols = (width + step - 1) / step;
  // Locals: the compiler cannot keep them in registers through the
  // push_backs otherwise.
  const uint8_t only_label = pass.only_label;
  const int v_floor = pass.v_floor;
  uint8_t* maxima = !kFiltered && pass.maxima != nullptr ? pass.maxima->Row(j) : nullptr;
  uint8_t current = 0;
  int start = 0;
  // The first sample at or after the block's first pixel, kept by adding
  // (two integer divisions per block were a sixth of the coarse pass); a
  // step dividing the block gives the same count of samples to each.
  int i_begin = 0;
  const int per_block = kBlock % step == 0 ? kBlock / step : 0;
  // Blocks of 16 pixels whose every byte is below skip_below hold no
  // marker pixel (see DarkSkipThreshold) and are passed over with three
  // vector loads instead of 16 / step table lookups.
  for (int block = 0; block < width; block += kBlock) {
    const int block_end = std::min(block + kBlock, width);
    int i_end = i_begin;
    if (per_block > 0) {
      i_end = std::min(i_begin + per_block, cols);
    } else {
      while (i_end * step < block_end) ++i_end;
    }
    const int i_first = i_begin;
    i_begin = i_end;
    if (skip_below > 0 && block_end - block == kBlock && IsDarkBlock(row + 3 * block, skip_below)) {
      if (current != 0)
        runs.push_back({j, start, i_first - 1, current, static_cast<int>(runs.size())});
      current = 0;
      continue;
    }
    if (maxima != nullptr)
      maxima[block / kBlock] = block_end - block == kBlock ? BlockMax(row + 3 * block) : 255;
    for (int i = i_first; i < i_end; ++i) {
      const uint8_t* p = row + 3 * i * step;
      uint8_t l = table[ColorLut::Index(p[0], p[1], p[2])];
      if constexpr (kFiltered) {
        if (only_label != 0 && l != only_label) l = 0;
        if (v_floor > 0 && l != 0 && ValueOf(p) < v_floor) l = 0;
      }
      if (l != current) {
        if (current != 0) runs.push_back({j, start, i - 1, current, static_cast<int>(runs.size())});
        current = l;
        start = i;
      }
    }
  }
  if (current != 0) runs.push_back({j, start, cols - 1, current, static_cast<int>(runs.size())});
}

// Gathers the runs of each union-find root into a component.
std::vector<Component> CollectComponents(std::vector<Run>& runs, const Pass& pass) {
  std::vector<int> index_of_root(runs.size(), -1);
  std::vector<Component> components;
  const int step = pass.step;
  for (int r = 0; r < static_cast<int>(runs.size()); ++r) {
    const int root = FindRoot(runs, r);
    int& idx = index_of_root[root];
    const Run& run = runs[r];
    const int px0 = pass.roi.x + run.x0 * step, px1 = pass.roi.x + run.x1 * step,
              py = pass.roi.y + run.y * step;
    if (idx < 0) {
      idx = static_cast<int>(components.size());
      components.push_back({run.label, px0, py, px1, py, 0, r, r});
    } else {
      runs[components[idx].last_run].next = r;
      components[idx].last_run = r;
    }
    Component& c = components[idx];
    c.x0 = std::min(c.x0, px0);
    c.x1 = std::max(c.x1, px1);
    c.y0 = std::min(c.y0, py);
    c.y1 = std::max(c.y1, py);
    c.n += run.x1 - run.x0 + 1;
  }
  return components;
}

// Labels the pass's samples and returns their 8-connected components. Runs
// are returned so that a component's samples can be listed.
std::vector<Component> FindComponents(const cv::Mat& bgr, const ColorLut& lut, const Pass& pass,
                                      std::vector<Run>* runs_out) {
  std::vector<Run>& runs = *runs_out;
  // Samples below v_floor are background too, so whole blocks below it can
  // be skipped as the dark ones are.
  const int skip_below = std::max(DarkSkipThreshold(lut.config()), pass.v_floor);
  runs.clear();
  const bool filtered = pass.only_label != 0 || pass.v_floor > 0;
  if (pass.maxima != nullptr && !filtered) pass.maxima->Reset(pass);
  int prev_begin = 0, prev_end = 0;
  const int rows = (pass.roi.height + pass.step - 1) / pass.step;
  for (int j = 0; j < rows; ++j) {
    const int row_begin = static_cast<int>(runs.size());
    if (filtered) {
      RowRuns<true>(bgr, lut, pass, j, skip_below, runs);
    } else {
      RowRuns<false>(bgr, lut, pass, j, skip_below, runs);
    }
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
  return CollectComponents(runs, pass);
}

// Merges overlapping rectangles until none overlap: a sweep over the
// rectangles sorted by left edge joins each to those starting before its
// right edge (union-find), the groups become their bounding boxes, and the
// sweep repeats while a bounding box grew into another. A photograph gives
// thousands of windows; comparing all pairs after every merge did not scale.
void MergeOverlapping(std::vector<cv::Rect>& rects) {
  bool merged = true;
  while (merged && rects.size() > 1) {
    merged = false;
    std::sort(rects.begin(), rects.end(),
              [](const cv::Rect& a, const cv::Rect& b) { return a.x < b.x; });
    std::vector<int> parent(rects.size());
    std::iota(parent.begin(), parent.end(), 0);
    const auto root = [&](int i) {
      while (parent[i] != i) i = parent[i] = parent[parent[i]];
      return i;
    };
    for (size_t i = 0; i < rects.size(); ++i) {
      const cv::Rect& a = rects[i];
      for (size_t k = i + 1; k < rects.size() && rects[k].x < a.x + a.width; ++k) {
        const cv::Rect& b = rects[k];
        if (b.y >= a.y + a.height || a.y >= b.y + b.height) continue;
        const int ra = root(static_cast<int>(i)), rb = root(static_cast<int>(k));
        if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
        merged = true;
      }
    }
    if (!merged) break;
    std::vector<cv::Rect> out;
    std::vector<int> index(rects.size(), -1);
    for (size_t i = 0; i < rects.size(); ++i) {
      const int r = root(static_cast<int>(i));
      if (index[r] < 0) {
        index[r] = static_cast<int>(out.size());
        out.push_back(rects[i]);
      } else {
        out[index[r]] |= rects[i];
      }
    }
    rects.swap(out);
  }
}

// The moment ellipse of a region: mean, covariance (with 1/12 per axis,
// the variance of a unit pixel square, so a digital disc of radius r gives
// r^2/4 as the continuous disc does), eigenvalues and inverse.
struct Ellipse {
  double n = 0, mx = 0, my = 0;
  double cxx = 0, cyy = 0, cxy = 0;
  double l1 = 0, l2 = 0;             // l1 >= l2 > 0
  double ixx = 0, iyy = 0, ixy = 0;  // inverse covariance

  // From the sums of 1, x, y, x^2, y^2, xy over the region's pixel centres.
  static Ellipse FromSums(double n, double sx, double sy, double sxx, double syy, double sxy) {
    Ellipse e;
    e.n = n;
    e.mx = sx / n;
    e.my = sy / n;
    e.cxx = sxx / n - e.mx * e.mx + 1.0 / 12.0;
    e.cyy = syy / n - e.my * e.my + 1.0 / 12.0;
    e.cxy = sxy / n - e.mx * e.my;
    const double half_tr = (e.cxx + e.cyy) / 2.0;
    const double disc =
        std::sqrt(std::max(0.0, (e.cxx - e.cyy) * (e.cxx - e.cyy) / 4.0 + e.cxy * e.cxy));
    e.l1 = half_tr + disc;
    e.l2 = std::max(half_tr - disc, 1e-12);
    const double det = std::max(e.cxx * e.cyy - e.cxy * e.cxy, 1e-12);
    e.ixx = e.cyy / det;
    e.iyy = e.cxx / det;
    e.ixy = -e.cxy / det;
    return e;
  }
  double Mahalanobis2(double x, double y) const {
    const double dx = x - mx, dy = y - my;
    return dx * dx * ixx + 2.0 * dx * dy * ixy + dy * dy * iyy;
  }
  double Aspect() const { return std::sqrt(l2 / l1); }
  // Pixel centres of row y inside the ellipse d^T C^-1 d <= 4 k^2 (k = 1:
  // the moment ellipse): [*lo, *hi].
  bool Chord(double y, int* lo, int* hi, double k = 1.0) const {
    const double dy = y - my, b = 2 * ixy * dy, c = iyy * dy * dy - 4.0 * k * k;
    const double disc = b * b - 4 * ixx * c;
    if (disc < 0) return false;
    const double r = std::sqrt(disc);
    // cvCeil and cvFloor: inline, where std:: ones are calls without SSE4.1.
    *lo = cvCeil(mx + (-b - r) / (2 * ixx));
    *hi = cvFloor(mx + (-b + r) / (2 * ixx));
    return *lo <= *hi;
  }
};

// Moment ellipse of runs (in the runs' own sample units), from the
// closed-form sums of 1, x, x^2 over each run.
Ellipse EllipseOfRuns(const std::vector<Run>& runs, const Component& c) {
  double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  const auto sq = [](double k) { return k * (k + 1) * (2 * k + 1) / 6.0; };
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    const double x0 = run.x0, x1 = run.x1, y = run.y, k = x1 - x0 + 1;
    const double s1 = k * (x0 + x1) / 2.0;
    n += k;
    sx += s1;
    sy += k * y;
    sxx += sq(x1) - sq(x0 - 1.0);
    syy += k * y * y;
    sxy += s1 * y;
  }
  return Ellipse::FromSums(n, sx, sy, sxx, syy, sxy);
}

// 1 - |runs xor moment ellipse| / area, row by row from the runs and the
// ellipse's chords: time in rows, not pixels. The runs are in row order.
double CircularityOfRuns(const std::vector<Run>& runs, const Component& c, const Ellipse& e) {
  if (c.first_run < 0) return 0;
  const double half_h = 2.0 * std::sqrt(e.cyy);
  const int y_lo = std::min(runs[c.first_run].y, static_cast<int>(std::floor(e.my - half_h)));
  const int y_hi = std::max(runs[c.last_run].y, static_cast<int>(std::ceil(e.my + half_h)));
  double mismatch = 0;
  int k = c.first_run;
  for (int y = y_lo; y <= y_hi; ++y) {
    int lo = 0, hi = -1;
    const bool chord = e.Chord(y, &lo, &hi);
    double in_row = 0, overlap = 0;
    for (; k >= 0 && runs[k].y == y; k = runs[k].next) {
      const Run& run = runs[k];
      in_row += run.x1 - run.x0 + 1;
      if (chord) overlap += std::max(0, std::min(run.x1, hi) - std::max(run.x0, lo) + 1);
    }
    mismatch += in_row + (chord ? hi - lo + 1 : 0) - 2 * overlap;
  }
  return std::max(0.0, 1.0 - mismatch / e.n);
}

// What the coarse samples say of a component: whether it can be one marker
// at all. A blob larger than max_area, longer than a disc of max_area, or
// far from an ellipse is settled here, in time proportional to its runs
// (kAccepted: worth measuring). Fills the blob's box, count and, for large
// blobs, shape.
BlobVerdict CoarseVerdict(const Component& c, const std::vector<Run>& runs, int step,
                          const MarkerSpec& spec, Blob* blob) {
  const double area = c.n * step * step;
  blob->id = spec.id;
  blob->bbox = cv::Rect(cv::Point(c.x0, c.y0), cv::Point(c.x1 + step, c.y1 + step));
  blob->pixel_count = area;
  if (area > spec.max_area_px * 1.3 + 4.0 * step * step) return BlobVerdict::kTooLarge;
  const double longest = std::max(c.x1 - c.x0, c.y1 - c.y0) + 1.0;
  const double max_diameter = 2.0 * std::sqrt(spec.max_area_px * 1.3 / (CV_PI * spec.min_aspect));
  if (longest > max_diameter + 2.0 * step + 2.0) return BlobVerdict::kElongated;
  // Small blobs are measured at full resolution whatever their coarse
  // shape (a few samples say little about it); large ones must already
  // look like an ellipse.
  if (c.n < 150) return BlobVerdict::kAccepted;
  const Ellipse e = EllipseOfRuns(runs, c);
  blob->aspect = e.Aspect();
  // An elongated blob's circularity is not needed (it walks every row).
  if (blob->aspect < spec.min_aspect - 0.1) return BlobVerdict::kElongated;
  blob->circularity = CircularityOfRuns(runs, c, e);
  if (blob->circularity < spec.min_circularity - 0.08) return BlobVerdict::kNotRound;
  return BlobVerdict::kAccepted;
}

// A blob at full resolution: its window (the blob plus a margin, clipped to
// the image), its mask over the window, its moment ellipse and, for the
// centroid, per-pixel classes (0 background, 1 edge band, 2 interior).
struct MeasureState {
  MeasureState(const cv::Mat& image, const ColorLut& table, uint8_t blob_label)
      : bgr(image), lut(table), label(blob_label) {}

  const cv::Mat& bgr;
  const ColorLut& lut;
  uint8_t label;
  const core::Intrinsics* lens = nullptr;  // SegmentOptions::lens, where known
  cv::Rect win;
  cv::Mat mask;   // 1 on the blob's pixels, CV_8U over win
  cv::Rect bbox;  // of the mask's pixels, image coordinates
  Ellipse e;      // image coordinates
  cv::Mat cls;

  bool InMask(int x, int y) const {
    return x >= 0 && y >= 0 && x < win.width && y < win.height && mask.at<uint8_t>(y, x) != 0;
  }
  double Mahalanobis2(int x, int y) const { return e.Mahalanobis2(win.x + x, win.y + y); }
  const uint8_t* Pixel(int x, int y) const { return bgr.ptr<uint8_t>(win.y + y) + 3 * (win.x + x); }
};

// Sets the mask's pixels of component c's runs (found with step 1 in `roi`).
void DrawRuns(const std::vector<Run>& runs, const Component& c, const cv::Rect& roi,
              MeasureState& s) {
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    const int y = roi.y + run.y, x0 = roi.x + run.x0, x1 = roi.x + run.x1;
    std::memset(s.mask.ptr<uint8_t>(y - s.win.y) + (x0 - s.win.x), 1,
                static_cast<size_t>(x1 - x0 + 1));
  }
}

// The window: component c's box grown by margin_px and clipped to the
// image; and c's mask in it.
void MaskFromRuns(const std::vector<Run>& runs, const Component& c, const cv::Rect& roi,
                  int margin_px, MeasureState& s) {
  const int m = margin_px;
  s.win = cv::Rect(c.x0 - m, c.y0 - m, c.x1 - c.x0 + 1 + 2 * m, c.y1 - c.y0 + 1 + 2 * m) &
          cv::Rect(0, 0, s.bgr.cols, s.bgr.rows);
  s.mask = cv::Mat(s.win.size(), CV_8U, cv::Scalar(0));
  DrawRuns(runs, c, roi, s);
}

// The mask's bounding box and moment ellipse (image coordinates).
void MomentsOfMask(MeasureState& s) {
  double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  int x0 = s.win.width, y0 = s.win.height, x1 = -1, y1 = -1;
  for (int y = 0; y < s.win.height; ++y) {
    const uint8_t* mr = s.mask.ptr<uint8_t>(y);
    const double gy = s.win.y + y;
    for (int x = 0; x < s.win.width; ++x) {
      if (mr[x] == 0) continue;
      const double gx = s.win.x + x;
      n += 1;
      sx += gx;
      sy += gy;
      sxx += gx * gx;
      syy += gy * gy;
      sxy += gx * gy;
      x0 = std::min(x0, x);
      x1 = std::max(x1, x);
      y0 = std::min(y0, y);
      y1 = std::max(y1, y);
    }
  }
  s.bbox = n > 0 ? cv::Rect(s.win.x + x0, s.win.y + y0, x1 - x0 + 1, y1 - y0 + 1) : cv::Rect();
  if (n > 0) s.e = Ellipse::FromSums(n, sx, sy, sxx, syy, sxy);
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
  return std::max(0.0, 1.0 - mismatch / s.e.n);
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
  const double radius_eq = 2.0 * std::pow(s.e.l1 * s.e.l2, 0.25);
  double max_dev = 0;
  for (double r : rho) max_dev = std::max(max_dev, std::abs(r - rho_mean));
  return max_dev * radius_eq;
}

// Mean colours the edge weights interpolate between, for the window.
struct ColourLevels {
  cv::Vec3d bg;  // background pixels (not in or next to the blob, no other marker's colour)
  cv::Vec3d fg;  // interior pixels, or the blob's brightest pixel when it has none
};

// A pixel counts as background for the edge weights unless it is another
// marker's colour (its own hue is a darker region the blob was cut from).
bool BackgroundFor(const MeasureState& s, const uint8_t* p) {
  const uint8_t l = s.lut.Label(p[0], p[1], p[2]);
  return l == 0 || l == s.label;
}

// Classifies the window's pixels (background, edge band, interior) into
// s.cls and measures the mean colours of the interior and the background.
ColourLevels ClassifyPixels(MeasureState& s) {
  const cv::Rect& win = s.win;
  s.cls = cv::Mat(win.size(), CV_8U, cv::Scalar(0));
  cv::Vec3d fg_sum(0, 0, 0), bg_sum(0, 0, 0), brightest(0, 0, 0);
  double fg_n = 0, bg_n = 0;
  for (int y = 0; y < win.height; ++y) {
    for (int x = 0; x < win.width; ++x) {
      const uint8_t* p = s.Pixel(x, y);
      const cv::Vec3d c(p[0], p[1], p[2]);
      const bool inside = s.InMask(x, y);
      if (inside && ValueOf(p) > std::max({brightest[0], brightest[1], brightest[2]}))
        brightest = c;
      if (inside && s.InMask(x - 1, y) && s.InMask(x + 1, y) && s.InMask(x, y - 1) &&
          s.InMask(x, y + 1)) {
        s.cls.at<uint8_t>(y, x) = 2;
        fg_sum += c;
        fg_n += 1;
        continue;
      }
      bool near = inside;
      for (int dy = -1; dy <= 1 && !near; ++dy) {
        for (int dx = -1; dx <= 1 && !near; ++dx) near = s.InMask(x + dx, y + dy);
      }
      if (near) {
        s.cls.at<uint8_t>(y, x) = 1;
      } else if (BackgroundFor(s, p)) {
        bg_sum += c;
        bg_n += 1;
      }
    }
  }
  return {bg_n > 0 ? cv::Vec3d(bg_sum / bg_n) : cv::Vec3d(0, 0, 0),
          fg_n > 0 ? cv::Vec3d(fg_sum / fg_n) : brightest};
}

// Mean colour of the pixels of class `k` within `radius` of (x, y) (for
// class 0, only those that count as background); false if there are none.
bool LocalMean(const MeasureState& s, int x, int y, int radius, uint8_t k, cv::Vec3d* mean) {
  cv::Vec3d sum(0, 0, 0);
  double n = 0;
  for (int yy = std::max(0, y - radius); yy <= std::min(s.win.height - 1, y + radius); ++yy) {
    for (int xx = std::max(0, x - radius); xx <= std::min(s.win.width - 1, x + radius); ++xx) {
      if (s.cls.at<uint8_t>(yy, xx) != k) continue;
      const uint8_t* p = s.Pixel(xx, yy);
      if (k == 0 && !BackgroundFor(s, p)) continue;
      sum += cv::Vec3d(p[0], p[1], p[2]);
      n += 1;
    }
  }
  if (n == 0) return false;
  *mean = sum / n;
  return true;
}

// Coverage of edge-band pixel (x, y): the pixel is a blend alpha * F +
// (1 - alpha) * B of the marker's colour F (interior pixels in its 3x3, else
// 5x5, so shading cancels) and the background B (background pixels in its
// 5x5: the dark room on one side, a darker region of the marker's own hue
// on another), so alpha is the projection of (p - B) on (F - B).
double EdgeCoverage(const MeasureState& s, const ColourLevels& levels, int x, int y) {
  cv::Vec3d f = levels.fg, b = levels.bg;
  if (!LocalMean(s, x, y, 1, 2, &f)) LocalMean(s, x, y, 2, 2, &f);
  LocalMean(s, x, y, 2, 0, &b);
  const cv::Vec3d d = f - b;
  const double d2 = d.dot(d);
  if (d2 < 9.0) return s.InMask(x, y) ? 1.0 : 0.0;
  const uint8_t* p = s.Pixel(x, y);
  const cv::Vec3d q(p[0] - b[0], p[1] - b[1], p[2] - b[2]);
  return std::clamp(q.dot(d) / d2, 0.0, 1.0);
}

// Sub-pixel centroid: the centre of the marker's silhouette is the
// coverage-weighted mean of pixel centres. Inside the blob a pixel is
// fully covered; at the edge its weight is its coverage (EdgeCoverage).
// Pixels of another marker's colour weigh 0. Sets area_px, u and v.
void CoverageCentroid(const MeasureState& s, const ColourLevels& levels, Blob& blob) {
  const cv::Rect& win = s.win;
  double w_sum = 0, wx = 0, wy = 0;
  for (int y = 0; y < win.height; ++y) {
    for (int x = 0; x < win.width; ++x) {
      const uint8_t k = s.cls.at<uint8_t>(y, x);
      if (k == 0) continue;
      double w = 1.0;
      if (k == 1) {
        if (!BackgroundFor(s, s.Pixel(x, y))) continue;  // another marker's pixel
        w = EdgeCoverage(s, levels, x, y);
      }
      w_sum += w;
      wx += w * (win.x + x);
      wy += w * (win.y + y);
    }
  }
  blob.area_px = w_sum;
  blob.u = w_sum > 0 ? wx / w_sum : s.e.mx;
  blob.v = w_sum > 0 ? wy / w_sum : s.e.my;
}

// Hue spread of the interior: the circular standard deviation (radians) of
// the chroma direction in the opponent plane. A painted sphere keeps one
// hue under any shading; fruit skin, fur and foliage do not.
double HueSpread(const MeasureState& s) {
  double sc = 0, ss = 0, n = 0;
  for (int y = 0; y < s.win.height; ++y) {
    for (int x = 0; x < s.win.width; ++x) {
      if (s.cls.at<uint8_t>(y, x) != 2) continue;
      const uint8_t* p = s.Pixel(x, y);
      const double a = p[2] - 0.5 * (p[1] + p[0]), b = 0.8660254 * (p[1] - p[0]);
      const double r = std::sqrt(a * a + b * b);
      if (r < 1e-9) continue;
      sc += a / r;
      ss += b / r;
      n += 1;
    }
  }
  if (n == 0) return CV_PI;
  const double length = std::hypot(sc, ss) / n;
  // A noise-free blob of one exact hue rounds `length` a hair above 1.
  return std::sqrt(-2.0 * std::log(std::clamp(length, 1e-9, 1.0)));
}

// Texture of the interior: mean |4-neighbour Laplacian of V| over the mean
// V. Shading on a sphere is smooth (the Laplacian is the camera's noise);
// texture (fur, leaves, print, brick) is not.
double Texture(const MeasureState& s) {
  double lap = 0, v_sum = 0, n = 0;
  const auto v = [&](int x, int y) { return static_cast<double>(ValueOf(s.Pixel(x, y))); };
  for (int y = 1; y + 1 < s.win.height; ++y) {
    for (int x = 1; x + 1 < s.win.width; ++x) {
      if (s.cls.at<uint8_t>(y, x) != 2) continue;
      const double c = v(x, y);
      lap += std::abs(4 * c - v(x - 1, y) - v(x + 1, y) - v(x, y - 1) - v(x, y + 1));
      v_sum += c;
      n += 1;
    }
  }
  return n > 0 ? lap / std::max(v_sum, 1.0) : 1.0;
}

// Quality 0..1: shape (circularity and edge error between their limit and
// a clean sphere's values), hue spread and texture, multiplied.
double Quality(const MeasureState& s, const Blob& blob, const MarkerSpec& spec) {
  const double circ = std::clamp(
      (blob.circularity - spec.min_circularity) / std::max(0.97 - spec.min_circularity, 0.01), 0.0,
      1.0);
  const double edge = std::clamp(
      (spec.max_edge_error_px - blob.edge_error_px) / std::max(spec.max_edge_error_px - 0.6, 0.05),
      0.0, 1.0);
  const double hue = HueSpread(s), texture = Texture(s);
  const double q_hue = std::exp(-std::pow(hue / 0.12, 2));
  const double q_texture = std::clamp(1.0 - (texture - 0.06) / 0.12, 0.0, 1.0);
  return std::sqrt(circ * edge) * q_hue * q_texture;
}

// The area and shape limits, in order: the first one a blob fails names
// its verdict.
BlobVerdict ShapeVerdict(const Blob& blob, const MarkerSpec& spec, const cv::Size& image) {
  const cv::Rect& b = blob.bbox;
  // Partly outside the image: its centroid would be biased.
  if (b.x == 0 || b.y == 0 || b.x + b.width == image.width || b.y + b.height == image.height)
    return BlobVerdict::kClipped;
  if (blob.pixel_count < spec.min_area_px) return BlobVerdict::kTooSmall;
  if (blob.pixel_count > spec.max_area_px) return BlobVerdict::kTooLarge;
  if (blob.aspect < spec.min_aspect) return BlobVerdict::kElongated;
  if (blob.circularity < spec.min_circularity || blob.edge_error_px > spec.max_edge_error_px) {
    return BlobVerdict::kNotRound;
  }
  return BlobVerdict::kAccepted;
}

// Shape, quality and centroid of a blob whose window and mask are set.
Blob MeasureMask(MeasureState& s) {
  const MarkerSpec& spec = s.lut.config().markers[s.label - 1];
  MomentsOfMask(s);
  Blob blob;
  blob.id = spec.id;
  blob.bbox = s.bbox;
  blob.pixel_count = s.e.n;
  if (s.e.n == 0) {
    blob.verdict = BlobVerdict::kTooSmall;
    return blob;
  }
  blob.aspect = s.e.Aspect();
  blob.circularity = Circularity(s);
  blob.edge_error_px = EdgeErrorPx(s);
  blob.verdict = ShapeVerdict(blob, spec, s.bgr.size());
  if (blob.verdict != BlobVerdict::kAccepted) return blob;
  const ColourLevels levels = ClassifyPixels(s);
  CoverageCentroid(s, levels, blob);
  blob.quality = Quality(s, blob, spec);
  if (blob.quality < spec.min_quality) blob.verdict = BlobVerdict::kLowQuality;
  return blob;
}

// ---- the brightness split ----

// Brightness of a component's samples: the region's level (the lower
// quartile of V), the threshold above which samples are marker candidates,
// and the region's mean colour.
struct RegionLevels {
  int v_region = 0;
  int threshold = 256;
  bool enough_bright = false;  // samples above the threshold to hold a marker's core
  cv::Vec3d region_bgr;
  // Painted and evenly lit (V between its 15th and 45th percentiles within
  // 6%), as the outline fit assumes; a photograph's texture is not.
  bool flat = false;
  double v_region_mean = 0;  // V of region_bgr
};

// HasSamplesAtLeast for a pass that kept its block maxima: only the
// samples of blocks whose brightest byte reaches the threshold are read.
bool HasSamplesAtLeastByBlocks(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs,
                               const Pass& pass, int threshold, int enough) {
  const BlockMaxima& maxima = *pass.maxima;
  const int step = pass.step;
  int count = 0;
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    const uint8_t* block_max = maxima.Row(run.y);
    const uint8_t* row = bgr.ptr<uint8_t>(pass.roi.y + run.y * step) + 3 * pass.roi.x;
    int block = run.x0 * step / kBlock;
    for (int i = run.x0; i <= run.x1; ++block) {
      const int next = std::min(run.x1 + 1, maxima.first_sample[static_cast<size_t>(block) + 1]);
      if (block_max[block] >= threshold) {
        for (; i < next; ++i) count += ValueOf(row + 3 * i * step) >= threshold;
        if (count >= enough) return true;
      }
      i = next;
    }
  }
  return false;
}

// Whether component c (found by `pass`) has `enough` samples at or above
// V = threshold; it stops at the enough-th (a region a marker touches
// need not be read to its end). The region is below it: 16 pixels at a
// time pass with the dark-block test where they fit in the image; the rest
// are counted branch-free (a histogram's increments of the few bins a flat
// region fills wait on each other, a comparison does not).
bool HasSamplesAtLeast(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs,
                       const Pass& pass, int threshold, int enough) {
  if (threshold > 255) return false;
  if (pass.maxima != nullptr)
    return HasSamplesAtLeastByBlocks(bgr, c, runs, pass, threshold, enough);
  const int step = pass.step, in_block = (kBlock - 1) / step + 1;
  const int last_block_x = bgr.cols - kBlock;  // image x of the last whole block
  int count = 0;
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    const uint8_t* row = bgr.ptr<uint8_t>(pass.roi.y + run.y * step) + 3 * pass.roi.x;
    int i = run.x0;
    for (; i + in_block - 1 <= run.x1 && pass.roi.x + i * step <= last_block_x; i += in_block) {
      const uint8_t* p = row + 3 * i * step;
      if (IsDarkBlock(p, threshold)) continue;
      for (int k = 0; k < in_block; ++k) count += ValueOf(p + 3 * k * step) >= threshold;
      if (count >= enough) return true;
    }
    for (; i <= run.x1; ++i) count += ValueOf(row + 3 * i * step) >= threshold;
    if (count >= enough) return true;
  }
  return false;
}

// The V histogram of every row_stride-th sample row of component c (about
// a thousand samples: the levels are percentiles). Runs come in row order,
// so the stride test (a division) is made once per row, not per run.
std::array<int, 256> ValueHistogram(const cv::Mat& bgr, const Component& c,
                                    const std::vector<Run>& runs, const Pass& pass,
                                    double* samples) {
  const int row_stride = std::max(1, static_cast<int>(c.n / 1024.0));
  std::array<int, 256> hist{};
  double n = 0;
  int row_seen = -1;
  bool row_kept = false;
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    if (run.y != row_seen) {
      row_seen = run.y;
      row_kept = run.y % row_stride == 0;
    }
    if (!row_kept) continue;
    const uint8_t* row = bgr.ptr<uint8_t>(pass.roi.y + run.y * pass.step) + 3 * pass.roi.x;
    for (int i = run.x0; i <= run.x1; ++i) ++hist[ValueOf(row + 3 * i * pass.step)];
    n += run.x1 - run.x0 + 1;
  }
  *samples = n;
  return hist;
}

// The levels read from a component's V histogram, and whether the
// component can hold a split marker at all: flat, with at least
// `enough_bright` samples (all of them counted) above the threshold.
RegionLevels HistogramLevels(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs,
                             const Pass& pass, int enough_bright) {
  double n = 0;
  const std::array<int, 256> hist = ValueHistogram(bgr, c, runs, pass, &n);
  RegionLevels out;
  double seen = 0;
  int v10 = 0;
  while (v10 < 255 && (seen += hist[v10]) < 0.15 * n) ++v10;
  seen = 0;
  while (out.v_region < 255 && (seen += hist[out.v_region]) < 0.25 * n) ++out.v_region;
  int v40 = out.v_region;
  while (v40 < 255 && (seen += hist[v40 + 1]) < 0.45 * n) ++v40;
  out.flat = v40 - v10 <= std::max(4.0, 0.06 * out.v_region);
  // A marker at least 1.5x as bright as the region has most of its pixels
  // above 1.25x (its shading darkens only a crescent at the limb).
  out.threshold = std::max(static_cast<int>(std::ceil(1.25 * out.v_region)), out.v_region + 12);
  out.enough_bright =
      out.flat && HasSamplesAtLeast(bgr, c, runs, pass, out.threshold, enough_bright);
  return out;
}

// The region's mean colour: samples of V <= 1.1 V_r + 2, from every
// row_stride-th sample row only (a few thousand samples: a statistic; the
// colour sums cost most on a large component).
void RegionColour(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs,
                  const Pass& pass, RegionLevels& levels) {
  const int row_stride = std::max(1, static_cast<int>(c.n / 4096.0));
  const double v_max = 1.1 * levels.v_region + 2;
  cv::Vec3d region(0, 0, 0);
  double region_n = 0;
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    if (run.y % row_stride != 0) continue;
    const uint8_t* row = bgr.ptr<uint8_t>(pass.roi.y + run.y * pass.step) + 3 * pass.roi.x;
    for (int i = run.x0; i <= run.x1; ++i) {
      const uint8_t* p = row + 3 * i * pass.step;
      if (ValueOf(p) > v_max) continue;
      region += cv::Vec3d(p[0], p[1], p[2]);
      region_n += 1;
    }
  }
  levels.region_bgr = region_n > 0 ? cv::Vec3d(region / region_n) : cv::Vec3d(0, 0, 0);
  levels.v_region_mean =
      std::max({levels.region_bgr[0], levels.region_bgr[1], levels.region_bgr[2]});
}

// Whether pixel p looks like the region: within max(12, 0.3 |F - B|) of B.
bool RegionLike(const uint8_t* p, const cv::Vec3d& region, double tol2) {
  const cv::Vec3d c(p[0] - region[0], p[1] - region[1], p[2] - region[2]);
  return c.dot(c) < tol2;
}

// The region in the window: pixels of the label that look like the region
// and connect (4-neighbours, through such pixels) to one well outside the
// seed (beyond 1.8 of its radii). The marker's own shaded limb may match the
// region's colour, but lies inside the marker, cut off by the seed and the
// dark room.
cv::Mat RegionMask(const MeasureState& s, const cv::Vec3d& region, double tol2) {
  double n = 0, sx = 0, sy = 0;
  // Pixels of the label that look like the region, outside the seed.
  cv::Mat candidates(s.win.size(), CV_8U);
  for (int y = 0; y < s.win.height; ++y) {
    const uint8_t* mask_row = s.mask.ptr<uint8_t>(y);
    const uint8_t* p = s.Pixel(0, y);
    uint8_t* out_row = candidates.ptr<uint8_t>(y);
    for (int x = 0; x < s.win.width; ++x, p += 3) {
      if (mask_row[x] != 0) {
        n += 1;
        sx += x;
        sy += y;
        out_row[x] = 0;
        continue;
      }
      out_row[x] = s.lut.Label(p[0], p[1], p[2]) == s.label && RegionLike(p, region, tol2);
    }
  }
  cv::Mat out(s.win.size(), CV_8U, cv::Scalar(0));
  if (n == 0) return out;
  // The seed is the brighter 60% or more of the marker, so its limb lies
  // within ~1.3 of the seed's radii from the seed's centre.
  const double cx = sx / n, cy = sy / n, r_out = 1.8 * std::sqrt(n / CV_PI) + 2.0;
  // The candidates' 4-connected components that reach beyond r_out.
  cv::Mat labels;
  const int count = cv::connectedComponents(candidates, labels, 4, CV_32S);
  std::vector<uint8_t> reaches_out(static_cast<size_t>(count), 0);
  for (int y = 0; y < s.win.height; ++y) {
    const int* label_row = labels.ptr<int>(y);
    // Squared distances: std::hypot's overflow care costs here, per pixel.
    const double dy = y - cy;
    for (int x = 0; x < s.win.width; ++x) {
      const double dx = x - cx;
      if (label_row[x] != 0 && dx * dx + dy * dy > r_out * r_out) reaches_out[label_row[x]] = 1;
    }
  }
  for (int y = 0; y < s.win.height; ++y) {
    const int* label_row = labels.ptr<int>(y);
    uint8_t* out_row = out.ptr<uint8_t>(y);
    for (int x = 0; x < s.win.width; ++x) out_row[x] = reaches_out[label_row[x]];
  }
  return out;
}

// Grows the seed (the marker's bright part) over the pixels of its label
// the threshold left out: the shaded limb and the blend with the dark room
// join freely, but a pixel beside the region (RegionMask, in its 3x3)
// joins only when it is closer to the marker's local colour F (mask pixels
// in its 3x3) than to the region's colour B: projection of (p - B) on
// (F - B) at least one half, the boundary of a blend.
void GrowIntoRegion(MeasureState& s, const cv::Vec3d& region, const cv::Vec3d& marker) {
  const cv::Vec3d span = marker - region;
  const cv::Mat region_mask = RegionMask(s, region, std::max(144.0, 0.09 * span.dot(span)));
  std::vector<cv::Point> queue;
  const auto push_neighbours = [&](int x, int y) {
    for (const cv::Point d : {cv::Point(1, 0), cv::Point(-1, 0), cv::Point(0, 1), cv::Point(0, -1)})
      queue.push_back(cv::Point(x, y) + d);
  };
  for (int y = 0; y < s.win.height; ++y) {
    for (int x = 0; x < s.win.width; ++x) {
      if (s.InMask(x, y)) push_neighbours(x, y);
    }
  }
  while (!queue.empty()) {
    const cv::Point q = queue.back();
    queue.pop_back();
    if (q.x < 0 || q.y < 0 || q.x >= s.win.width || q.y >= s.win.height || s.InMask(q.x, q.y) ||
        region_mask.at<uint8_t>(q.y, q.x) != 0)
      continue;
    const uint8_t* p = s.Pixel(q.x, q.y);
    if (s.lut.Label(p[0], p[1], p[2]) != s.label) continue;
    cv::Vec3d f(0, 0, 0);
    double n = 0;
    bool beside_region = false;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = q.x + dx, y = q.y + dy;
        if (x < 0 || y < 0 || x >= s.win.width || y >= s.win.height) continue;
        if (s.InMask(x, y)) {
          const uint8_t* m = s.Pixel(x, y);
          f += cv::Vec3d(m[0], m[1], m[2]);
          n += 1;
        }
        beside_region |= region_mask.at<uint8_t>(y, x) != 0;
      }
    }
    if (beside_region) {
      const cv::Vec3d d = f / n - region;
      const double d2 = d.dot(d);
      const cv::Vec3d c(p[0] - region[0], p[1] - region[1], p[2] - region[2]);
      if (d2 < 100.0 || c.dot(d) < 0.5 * d2) continue;
    }
    s.mask.at<uint8_t>(q.y, q.x) = 1;
    push_neighbours(q.x, q.y);
  }
}

// Shrinks the window to the mask's bounding box grown by `margin` (the
// margin a blob's own window has): the split's window leaves room for the
// region around the seed, which measuring the grown marker does not need.
void CropToMask(MeasureState& s, int margin) {
  cv::Mat points;
  cv::findNonZero(s.mask, points);
  if (points.empty()) return;
  const cv::Rect box = cv::boundingRect(points);
  const cv::Rect keep =
      cv::Rect(box.x - margin, box.y - margin, box.width + 2 * margin, box.height + 2 * margin) &
      cv::Rect(0, 0, s.win.width, s.win.height);
  s.mask = s.mask(keep).clone();
  s.win = cv::Rect(s.win.x + keep.x, s.win.y + keep.y, keep.width, keep.height);
}

// Mean colour of the mask's pixels.
cv::Vec3d MaskMean(const MeasureState& s) {
  cv::Vec3d sum(0, 0, 0);
  double n = 0;
  for (int y = 0; y < s.win.height; ++y) {
    for (int x = 0; x < s.win.width; ++x) {
      if (!s.InMask(x, y)) continue;
      const uint8_t* p = s.Pixel(x, y);
      sum += cv::Vec3d(p[0], p[1], p[2]);
      n += 1;
    }
  }
  return n > 0 ? cv::Vec3d(sum / n) : sum;
}

// Samples of component c outside 1.5 radii of ellipse e, by rows: a region
// the blob was cut from reaches well outside the marker; a marker's own
// shaded limb (or a bite taken out of it) does not.
double SamplesOutside(const Component& c, const std::vector<Run>& runs, const Pass& pass,
                      const Ellipse& e) {
  double outside = 0;
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    int lo = 0, hi = -1;
    double inside = 0;
    if (e.Chord(pass.roi.y + run.y * pass.step, &lo, &hi, 1.5)) {
      const int i0 = std::max(run.x0, static_cast<int>(std::ceil((lo - pass.roi.x) /
                                                                 static_cast<double>(pass.step)))),
                i1 = std::min(run.x1, static_cast<int>(std::floor((hi - pass.roi.x) /
                                                                  static_cast<double>(pass.step))));
      inside = std::max(0, i1 - i0 + 1);
    }
    outside += run.x1 - run.x0 + 1 - inside;
  }
  return outside;
}

constexpr int kMaxCoresPerComponent = 32;

// A split marker's mean V, its shaded limb included, over the region's:
// the issue's "at least 1.5x the region's" is of the marker's median, and
// the limb brings the mean of a marker at exactly 1.5x to 1.37-1.39x.
constexpr double kSplitBrightness = 1.3;
// A core's (the marker's brighter part's) least mean V over the region's,
// checked before any pixel is labelled (SplitByBrightness).
constexpr double kCoreBrightness = 1.4;

// Marker `blob`, cut from component c, is clearly brighter than the region
// (mean V at least kSplitBrightness x) and the region reaches well outside it.
bool SplitIsGenuine(const MeasureState& s, const Blob& blob, const Component& c,
                    const std::vector<Run>& runs, const Pass& pass, const RegionLevels& levels) {
  const cv::Vec3d m = MaskMean(s), b = levels.region_bgr;
  if (std::max({m[0], m[1], m[2]}) < kSplitBrightness * std::max({b[0], b[1], b[2]})) return false;
  const MarkerSpec& spec = s.lut.config().markers[s.label - 1];
  const double outside = SamplesOutside(c, runs, pass, s.e) * pass.step * pass.step;
  return outside >= std::max(spec.min_area_px, 0.2 * blob.pixel_count);
}

// ---- the silhouette of a split marker ----

// Bilinear colour at image point (x, y); false outside the image.
bool Bilinear(const cv::Mat& bgr, double x, double y, cv::Vec3d* out) {
  const int x0 = cvFloor(x), y0 = cvFloor(y);  // inline, unlike std::floor without SSE4.1
  if (x0 < 0 || y0 < 0 || x0 + 1 >= bgr.cols || y0 + 1 >= bgr.rows) return false;
  const double fx = x - x0, fy = y - y0;
  const uint8_t* a = bgr.ptr<uint8_t>(y0) + 3 * x0;
  const uint8_t* b = bgr.ptr<uint8_t>(y0 + 1) + 3 * x0;
  for (int k = 0; k < 3; ++k) {
    (*out)[k] =
        (1 - fy) * ((1 - fx) * a[k] + fx * a[k + 3]) + fy * ((1 - fx) * b[k] + fx * b[k + 3]);
  }
  return true;
}

// Label of the pixel nearest to image point (x, y); 0 outside the image.
uint8_t LabelAt(const MeasureState& s, double x, double y) {
  const int xi = cvRound(x), yi = cvRound(y);
  if (xi < 0 || yi < 0 || xi >= s.bgr.cols || yi >= s.bgr.rows) return 0;
  const uint8_t* p = s.bgr.ptr<uint8_t>(yi) + 3 * xi;
  return s.lut.Label(p[0], p[1], p[2]);
}

constexpr double kRayStep = 0.125;  // px between samples along a ray

// Where the ray from (cx, cy) along unit (dx, dy) leaves the marker into a
// background not of its colour (the dark room, not the region it was cut
// from), to sub-pixel accuracy: the edge distance is the integral of the
// coverage along the ray, alpha = projection of (p - B) on (F - B) with F
// the colour 1.25 px inside and B the colour 1.5-2 px outside (of the
// label's exit, then of the edge so found), which is unbiased for a
// box-filtered edge whatever the ray's angle to it. False
// when the ray first meets the marker's own hue, leaves the image, runs
// past r_max, or the contrast is too low to place the edge. The search for
// the exit starts at r_min.
bool EdgeOnRay(const MeasureState& s, double cx, double cy, double dx, double dy, double r_min,
               double r_max, cv::Point2d* edge) {
  // The first step off the marker's label: found in strides of four steps,
  // then placed within the stride (a ray that clips another label's pixel
  // corner for less than a stride may pass it; the edge it meets next is
  // checked as any other).
  double exit = -1;
  constexpr double kStride = 4 * kRayStep;
  // From r_min (half the marker's radius: its inner half is the marker's
  // own, and searching it read half of a ray's label samples) when the ray
  // is on the label there, else from the centre.
  const double r_start = LabelAt(s, cx + r_min * dx, cy + r_min * dy) == s.label
                             ? std::floor(r_min / kStride) * kStride
                             : 0.0;
  for (double r = r_start; r <= r_max; r += kStride) {
    if (LabelAt(s, cx + r * dx, cy + r * dy) == s.label) continue;
    exit = r;
    for (double q = std::max(0.0, r - kStride + kRayStep); q < r; q += kRayStep) {
      if (LabelAt(s, cx + q * dx, cy + q * dy) != s.label) {
        exit = q;
        break;
      }
    }
    break;
  }
  if (exit < 2.0) return false;
  const auto at = [&](double r, cv::Vec3d* c) {
    return Bilinear(s.bgr, cx + r * dx, cy + r * dy, c);
  };
  // Outside: 1-3 px beyond the exit, none of the marker's colour (a ray
  // that leaves into the region and comes out of it later is long gone).
  for (double r = exit + 1.0; r <= exit + 3.0; r += 0.5) {
    if (LabelAt(s, cx + r * dx, cy + r * dy) == s.label) return false;
  }
  // The edge's radius from a window of +-1.5 px around `centre`: the
  // integral of the coverage in steps of `step`, with F and B read at
  // fixed depths from it.
  const auto edge_near = [&](double centre, double step, double* radius) {
    cv::Vec3d f, b1, b2;
    const double r_in = centre - 1.5, r_out = centre + 1.5;
    if (!at(centre - 1.25, &f) || !at(r_out, &b1) || !at(r_out + 0.5, &b2)) return false;
    const cv::Vec3d b = 0.5 * (b1 + b2), d = f - b;
    const double d2 = d.dot(d);
    if (d2 < 30.0 * 30.0) return false;
    // Trapezoids; each sample's coverage serves the steps on both sides.
    double covered = 0, a0 = 0;
    cv::Vec3d c;
    if (!at(r_in, &c)) return false;
    a0 = std::clamp((c - b).dot(d) / d2, 0.0, 1.0);
    for (double r = r_in; r < r_out; r += step) {
      if (!at(r + step, &c)) return false;
      const double a1 = std::clamp((c - b).dot(d) / d2, 0.0, 1.0);
      covered += 0.5 * (a0 + a1) * step;
      a0 = a1;
    }
    *radius = r_in + covered;
    return true;
  };
  // The exit is where the nearest pixel's label changes, up to half a pixel
  // from the edge as the ray crosses the pixel grid, and F read at a depth
  // from it moved along the limb's shading with it: edge points scattered
  // by 0.12 px about the true outline. Once more around the first estimate,
  // F sits at one depth from the edge on every ray (0.067 px). The first
  // estimate only centres the second window: coarser steps do for it.
  double first = 0, radius = 0;
  if (!edge_near(exit, 2 * kRayStep, &first) || !edge_near(first, kRayStep, &radius)) return false;
  *edge = cv::Point2d(cx + radius * dx, cy + radius * dy);
  return true;
}

// Approximate distance of point p from ellipse e (along the ray from its
// centre, which for a near-circle is the normal).
double EllipseResidual(const cv::RotatedRect& e, const cv::Point2d& p) {
  const double a = e.size.width / 2.0, b = e.size.height / 2.0;
  const double t = e.angle * CV_PI / 180.0, c = std::cos(t), sn = std::sin(t);
  const double x = (p.x - e.center.x) * c + (p.y - e.center.y) * sn;
  const double y = -(p.x - e.center.x) * sn + (p.y - e.center.y) * c;
  const double rho = std::sqrt(x * x / (a * a) + y * y / (b * b));
  return rho > 0 ? (rho - 1.0) * std::hypot(x, y) / rho : -std::min(a, b);
}

// Least-squares circle through points (Kasa: x^2 + y^2 + D x + E y + F = 0,
// linear in D, E, F), as a rotated rectangle. Normal equations in
// coordinates about the points' mean, which keeps them well conditioned:
// a 3x3 solve, not the SVD of an N x 3 matrix (a sixth of the outline fit).
cv::RotatedRect FitCircle(const std::vector<cv::Point2d>& pts) {
  if (pts.size() < 3) return {};
  cv::Point2d mean(0, 0);
  for (const auto& p : pts) mean += p;
  mean *= 1.0 / static_cast<double>(pts.size());
  cv::Matx33d ata = cv::Matx33d::zeros();
  cv::Vec3d atb(0, 0, 0);
  for (const auto& p : pts) {
    const cv::Vec3d row(p.x - mean.x, p.y - mean.y, 1.0);
    const double rhs = -(row[0] * row[0] + row[1] * row[1]);
    ata += row * row.t();
    atb += rhs * row;
  }
  cv::Vec3d x;
  if (!cv::solve(ata, atb, x, cv::DECOMP_CHOLESKY)) return {};
  const double cx = -x[0] / 2, cy = -x[1] / 2;
  const double r2 = cx * cx + cy * cy - x[2];
  if (!(r2 > 0)) return {};
  const float d = static_cast<float>(2 * std::sqrt(r2));
  return cv::RotatedRect(
      cv::Point2f(static_cast<float>(mean.x + cx), static_cast<float>(mean.y + cy)),
      cv::Size2f(d, d), 0.f);
}

// An outline fitted to less than 105 degrees of arc is not trusted; one of
// less than 120 degrees only when its edge points lie within
// kShortArcResidualPx of it on average (a half-overlapped marker's do,
// ~0.035 px; the one fit on the rectangles of SegmentClutter that missed
// the centre by 0.65 px had 0.065).
constexpr double kMaxArcGap = 255.0 * CV_PI / 180.0;
constexpr double kShortArcGap = 240.0 * CV_PI / 180.0;
constexpr double kShortArcResidualPx = 0.05;

// Largest angular gap (radians) between edge points seen from `centre`.
double LargestGap(const std::vector<cv::Point2d>& pts, const cv::Point2d& centre) {
  std::vector<double> angles;
  for (const auto& p : pts) angles.push_back(std::atan2(p.y - centre.y, p.x - centre.x));
  std::sort(angles.begin(), angles.end());
  double gap = angles.empty() ? 2 * CV_PI : angles.front() + 2 * CV_PI - angles.back();
  for (size_t i = 1; i < angles.size(); ++i) gap = std::max(gap, angles[i] - angles[i - 1]);
  return gap;
}

// The area centroid of a sphere's silhouette from edge points on part of
// it, through the camera's lens: the outline is where the cone of rays
// from the camera's centre grazes the sphere, so every point's ray makes
// one angle with the cone's axis. Their unit rays then lie on a plane
// normal to the axis (least squares: the direction they scatter least
// along), and the silhouette is that cone projected through the lens
// (sampled every 4 degrees). False, *centroid untouched, where a point
// cannot be undistorted or the cone cannot be projected.
bool SilhouetteCentroidThroughLens(const core::Intrinsics& lens,
                                   const std::vector<cv::Point2d>& pts, cv::Point2d* centroid) {
  std::vector<Eigen::Vector3d> rays;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pts) {
    const auto n = lens.UndistortToNormalised(Eigen::Vector2d(p.x, p.y));
    if (!n.ok()) return false;
    rays.push_back(Eigen::Vector3d(n->x(), n->y(), 1.0).normalized());
    mean += rays.back();
  }
  mean /= static_cast<double>(rays.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& r : rays) scatter += (r - mean) * (r - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(scatter);
  Eigen::Vector3d axis = eigen.eigenvectors().col(0);  // eigenvalues ascend
  if (axis.z() < 0) axis = -axis;
  const double cos_half = std::clamp(mean.dot(axis), 0.0, 1.0);
  const double sin_half = std::sqrt(1.0 - cos_half * cos_half);
  const Eigen::Vector3d e1 = axis.unitOrthogonal(), e2 = axis.cross(e1);
  constexpr int kOutlineSamples = 90;
  std::array<Eigen::Vector2d, kOutlineSamples> outline;
  for (int k = 0; k < kOutlineSamples; ++k) {
    const double phi = 2.0 * CV_PI * k / kOutlineSamples;
    const auto px = lens.ProjectFromCamera(cos_half * axis +
                                           sin_half * (std::cos(phi) * e1 + std::sin(phi) * e2));
    if (!px) return false;
    outline[k] = *px;
  }
  // The polygon's area centroid (shoelace).
  double area2 = 0, gx = 0, gy = 0;
  for (int k = 0; k < kOutlineSamples; ++k) {
    const Eigen::Vector2d& a = outline[k];
    const Eigen::Vector2d& b = outline[(k + 1) % kOutlineSamples];
    const double cross = a.x() * b.y() - b.x() * a.y();
    area2 += cross;
    gx += (a.x() + b.x()) * cross;
    gy += (a.y() + b.y()) * cross;
  }
  if (std::abs(area2) < 1e-9) return false;
  *centroid = cv::Point2d(gx / (3.0 * area2), gy / (3.0 * area2));
  return true;
}

// The silhouette of a marker cut from a region of its hue: a circle fitted
// to the sub-pixel edge where the marker meets the dark room. Where it
// meets the region the edge is not used: its shaded limb passes through the
// region's brightness, so no colour test can place that edge. A sphere's
// image is nearly a circle (an ellipse of aspect ~0.95 at 20 degrees off
// axis), so part of its outline fixes it. Sets the blob's centroid (the
// circle's centre), area and shape from the fit.
bool FitSplitSilhouette(const MeasureState& s, Blob& blob, double* mean_residual) {
  const double r_eq = 2.0 * std::pow(s.e.l1 * s.e.l2, 0.25);
  const int n_rays = std::clamp(static_cast<int>(std::ceil(4.0 * CV_PI * r_eq)), 32, 512);
  std::vector<cv::Point2d> pts;
  for (int k = 0; k < n_rays; ++k) {
    const double a = 2.0 * CV_PI * k / n_rays;
    cv::Point2d p;
    if (EdgeOnRay(s, s.e.mx, s.e.my, std::cos(a), std::sin(a), 0.5 * r_eq, 1.5 * r_eq + 2.0, &p))
      pts.push_back(p);
  }
  // A ray that crossed the region and left it into the room meets an edge
  // farther out than the marker's: keep those near the median distance.
  std::vector<double> dist;
  for (const auto& p : pts) dist.push_back(std::hypot(p.x - s.e.mx, p.y - s.e.my));
  if (dist.empty()) return false;
  std::vector<double> sorted = dist;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2),
                   sorted.end());
  const double median = sorted[sorted.size() / 2];
  std::vector<cv::Point2d> near;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (std::abs(dist[i] - median) < std::max(1.5, 0.15 * median)) near.push_back(pts[i]);
  }
  // The rays start from the grown mask's centroid, which its missing limb
  // moves 1-2 px towards the room: the edge's distance from it then varies
  // by as much around the arc, and the median test above dropped the arc's
  // far ends (a third of it, sometimes all but 80-100 degrees). So those
  // points only seed the fit: the circle is fitted again to every edge
  // point within 0.5 px of the first (one farther off is a ray grazing
  // another object).
  cv::RotatedRect e;
  const auto fit_circle = [&e](const std::vector<cv::Point2d>& points) {
    if (points.size() < 12) return false;
    e = FitCircle(points);
    return e.size.width > 1 && e.size.height > 1;
  };
  if (!fit_circle(near)) return false;
  std::vector<cv::Point2d> fitted;
  for (const auto& p : pts) {
    if (std::abs(EllipseResidual(e, p)) < 0.5) fitted.push_back(p);
  }
  if (!fit_circle(fitted)) return false;
  pts.swap(fitted);
  // The outline must show at least ~105 degrees of arc to fix a circle.
  const double gap = LargestGap(pts, e.center);
  if (gap > kMaxArcGap) return false;
  double sum_abs = 0, max_abs = 0;
  for (const auto& p : pts) {
    const double r = std::abs(EllipseResidual(e, p));
    sum_abs += r;
    max_abs = std::max(max_abs, r);
  }
  const double a = e.size.width / 2.0, b = e.size.height / 2.0;
  // Through the lens where known; the circle's centre where that fails.
  cv::Point2d centre(e.center.x, e.center.y);
  if (s.lens) SilhouetteCentroidThroughLens(*s.lens, pts, &centre);
  blob.u = centre.x;
  blob.v = centre.y;
  blob.area_px = CV_PI * a * b;
  blob.aspect = std::min(a, b) / std::max(a, b);
  // The xor area of outline and ellipse is ~ perimeter x mean residual.
  blob.circularity =
      std::max(0.0, 1.0 - 2.0 * sum_abs / static_cast<double>(pts.size()) / std::sqrt(a * b));
  blob.edge_error_px = max_abs;
  *mean_residual = sum_abs / static_cast<double>(pts.size());
  // On a short arc the circle's radius and its centre along the arc's
  // middle trade off against each other: only a tight fit fixes both.
  return gap <= kShortArcGap || *mean_residual <= kShortArcResidualPx;
}

// A fitted outline whose edge points lie further than this from the circle
// on average is not a sphere's (a photograph's texture, a ragged patch);
// a marker's edge points lie ~0.1 px off (noise, shading at the limb).
constexpr double kMaxFitResidualPx = 0.15;
// A grown mask whose centroid is within this of the fitted outline's
// centre is right: its coverage centroid is the more accurate one. Where
// the limb is only a little darker than the region the mask falls short
// of it by less, and its centroid can be 0.2-0.3 px off though it agrees
// within 0.3 px: markers half over regions, lit with ambient 0.65, were
// 0.123 px rms off with 0.3 px here, 0.082 with 0.15 (0.056 and 0.067
// with ambient 0.8, where the limb stays brighter than the region).
constexpr double kMaskAgreesPx = 0.15;

// A split's grown mask alone is trusted (its outline fit failing) only
// where the region is at most this fraction of the seed's V: the limb then
// stays brighter than the region, and the mask reaches the marker's edge
// (its centroid within 0.1 px of the fit's, on the rectangles of
// SegmentClutter). At the issue's 1/1.5 the limb fades into the region and
// the mask falls 0.8-1.6 px short on that side.
constexpr double kMaskAloneRegionRatio = 0.5;

// Shape, quality and centroid of a marker cut from a region (its window
// and mask grown back over its limb), `region_ratio` the region's V over
// the seed's. The grown mask is measured as any blob; where the limb is as
// dark as the region the mask misses it, and its centroid moves towards the
// light: then the outline fitted to the edge against the room
// (FitSplitSilhouette) gives the centre, and without one the marker is
// not reported (kUnfitted) rather than reported off.
Blob MeasureSplit(MeasureState& s, double region_ratio) {
  const MarkerSpec& spec = s.lut.config().markers[s.label - 1];
  Blob mask_blob = MeasureMask(s);
  mask_blob.split = true;
  if (mask_blob.pixel_count == 0) return mask_blob;
  const auto mask_alone = [&] {
    if (mask_blob.verdict == BlobVerdict::kAccepted && region_ratio > kMaskAloneRegionRatio)
      mask_blob.verdict = BlobVerdict::kUnfitted;
    return mask_blob;
  };
  Blob fit = mask_blob;
  double residual = 0;
  if (!FitSplitSilhouette(s, fit, &residual) || residual > kMaxFitResidualPx) return mask_alone();
  fit.verdict = ShapeVerdict(fit, spec, s.bgr.size());
  if (fit.verdict != BlobVerdict::kAccepted) return mask_alone();
  if (mask_blob.verdict == BlobVerdict::kAccepted &&
      std::hypot(mask_blob.u - fit.u, mask_blob.v - fit.v) < kMaskAgreesPx)
    return mask_blob;
  ClassifyPixels(s);
  fit.quality = Quality(s, fit, spec);
  if (fit.quality < spec.min_quality) fit.verdict = BlobVerdict::kLowQuality;
  return fit;
}

// The seed of one core: the largest full-resolution component of the
// core's label and brightness in `win`, drawn into s's mask.
bool SeedMask(const cv::Mat& bgr, const ColorLut& lut, const cv::Rect& win, uint8_t label,
              int threshold, MeasureState& s) {
  std::vector<Run> fine_runs;
  auto seeds = FindComponents(bgr, lut, {win, 1, label, threshold}, &fine_runs);
  if (seeds.empty()) return false;
  const auto seed = std::max_element(seeds.begin(), seeds.end(),
                                     [](const auto& a, const auto& b) { return a.n < b.n; });
  s.win = win;
  s.mask = cv::Mat(win.size(), CV_8U, cv::Scalar(0));
  DrawRuns(fine_runs, *seed, win, s);
  return true;
}

// Calls f(V) for each of component c's samples (found by `pass`).
template <typename F>
void ForEachValue(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs,
                  const Pass& pass, F&& f) {
  for (int r : RunsOf(c, runs)) {
    const Run& run = runs[r];
    const uint8_t* row = bgr.ptr<uint8_t>(pass.roi.y + run.y * pass.step) + 3 * pass.roi.x;
    for (int i = run.x0; i <= run.x1; ++i) f(ValueOf(row + 3 * i * pass.step));
  }
}

// Mean V of component c's samples (found by `pass`).
double MeanValue(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs,
                 const Pass& pass) {
  double sum = 0;
  ForEachValue(bgr, c, runs, pass, [&](int v) { sum += v; });
  return c.n > 0 ? sum / c.n : 0.0;
}

// Whether c (found by `pass`) lacks a sample `slack` levels short of the
// peak margin above its marker's v_min: speckle at the value threshold.
bool IsFaint(const cv::Mat& bgr, const Component& c, const std::vector<Run>& runs, const Pass& pass,
             const MarkerSpec& spec, const SegmentOptions& options, int slack) {
  if (options.peak_margin_v <= 0) return false;
  // One sample at the bound is enough: with block maxima kept, only blocks
  // that reach it are read, from the first such block on.
  return !HasSamplesAtLeast(bgr, c, runs, pass, spec.v_min + options.peak_margin_v - slack, 1);
}

// Markers inside component c (found by `pass`) that cannot be one marker
// itself: the bright parts (V >= 1.25x the region's), each grown back over
// its shaded limb, measured and kept when the cut is genuine. Time goes
// with c's samples and the cores' windows. Returns whether one was accepted.
bool SplitByBrightness(const cv::Mat& bgr, const ColorLut& lut, const Component& c,
                       const std::vector<Run>& runs, const Pass& pass,
                       const SegmentOptions& options, std::vector<Blob>& out) {
  const MarkerSpec& spec = lut.config().markers[c.label - 1];
  const double cell = pass.step * pass.step;
  // A core of at least a quarter of min_area.
  const int enough_bright =
      std::max(1, static_cast<int>(std::ceil(spec.min_area_px / (4.0 * cell))));
  RegionLevels levels = HistogramLevels(bgr, c, runs, pass, enough_bright);
  // Only a flat region (painted, evenly lit) is split: in a photograph's
  // texture a bright patch of the hue is as likely a highlight on fruit as
  // a marker, and the split's cores cost most of a textured frame's time.
  // Decided from the histogram alone: most components end here.
  if (!levels.flat || levels.threshold > 255 || !levels.enough_bright) return false;
  RegionColour(bgr, c, runs, pass, levels);
  const cv::Rect image(0, 0, bgr.cols, bgr.rows);
  const cv::Rect box = cv::Rect(cv::Point(c.x0, c.y0), cv::Point(c.x1 + 1, c.y1 + 1)) & image;
  std::vector<Run> core_runs;
  auto cores = FindComponents(bgr, lut, {box, pass.step, c.label, levels.threshold}, &core_runs);
  int measured = 0;
  bool accepted = false;
  for (const Component& core : cores) {
    const double area = core.n * cell;
    if (area * 8.0 < spec.min_area_px || area > spec.max_area_px * 1.3) continue;
    // A core (the marker's brighter part, its samples' mean V) under
    // kCoreBrightness x the region's, before any pixel is labelled: in a
    // photograph's texture most are; a marker at 1.5x the region's has a
    // core of ~1.5x (its limb is what brings its mean to 1.37-1.39x).
    if (MeanValue(bgr, core, core_runs, {box, pass.step, c.label, 0}) <
        kCoreBrightness * levels.v_region_mean)
      continue;
    if (++measured > kMaxCoresPerComponent) break;
    // The limb below the threshold is at most ~0.4 of the core's radius.
    const int grow = pass.step + options.margin_px + static_cast<int>(0.6 * std::sqrt(area));
    const cv::Rect win = cv::Rect(cv::Point(core.x0 - grow, core.y0 - grow),
                                  cv::Point(core.x1 + grow + 1, core.y1 + grow + 1)) &
                         image;
    MeasureState s(bgr, lut, c.label);
    if (options.lens) s.lens = &*options.lens;
    if (!SeedMask(bgr, lut, win, c.label, levels.threshold, s)) continue;
    const cv::Vec3d seed_bgr = MaskMean(s);
    GrowIntoRegion(s, levels.region_bgr, seed_bgr);
    CropToMask(s, options.margin_px);
    const double seed_v = std::max({seed_bgr[0], seed_bgr[1], seed_bgr[2], 1.0});
    Blob blob = MeasureSplit(s, levels.v_region_mean / seed_v);
    if (blob.verdict == BlobVerdict::kAccepted && !SplitIsGenuine(s, blob, c, runs, pass, levels))
      continue;
    accepted |= blob.verdict == BlobVerdict::kAccepted;
    out.push_back(blob);
  }
  return accepted;
}

// ---- per component ----

// Measures full-resolution component c (found in `roi` with step 1); a
// component that fails the shape limits is tried for a brighter marker.
void MeasureComponent(const cv::Mat& bgr, const ColorLut& lut, const Component& c,
                      const std::vector<Run>& runs, const cv::Rect& roi,
                      const SegmentOptions& options, std::vector<Blob>& out) {
  const MarkerSpec& spec = lut.config().markers[c.label - 1];
  const Pass pass{roi, 1, c.label, 0};
  Blob coarse;
  const BlobVerdict verdict = CoarseVerdict(c, runs, 1, spec, &coarse);
  if (c.n < spec.min_area_px) {
    // Counted exactly at full resolution: too small to be a marker or to
    // hold one, so neither measured nor split (a speckled surface near a
    // threshold gives hundreds of these a frame).
    coarse.verdict = BlobVerdict::kTooSmall;
    out.push_back(coarse);
    return;
  }
  if (IsFaint(bgr, c, runs, pass, spec, options, 0)) {
    coarse.verdict = BlobVerdict::kFaint;
    out.push_back(coarse);
    return;
  }
  if (verdict != BlobVerdict::kAccepted) {
    // Larger or longer than any marker, or far from an ellipse: decided
    // from its runs, never measured.
    coarse.verdict = verdict;
    if (!SplitByBrightness(bgr, lut, c, runs, pass, options, out)) out.push_back(coarse);
    return;
  }
  MeasureState s(bgr, lut, c.label);
  MaskFromRuns(runs, c, roi, options.margin_px, s);
  Blob blob = MeasureMask(s);
  const bool shape_failed = blob.verdict == BlobVerdict::kNotRound ||
                            blob.verdict == BlobVerdict::kElongated ||
                            blob.verdict == BlobVerdict::kLowQuality;
  if (!shape_failed || !SplitByBrightness(bgr, lut, c, runs, pass, options, out))
    out.push_back(blob);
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
  if (!(refine_area_px >= 0)) return core::Fail("segment options: refine_area_px must be >= 0");
  if (peak_margin_v < 0 || peak_margin_v > 128)
    return core::Fail("segment options: peak_margin_v must be 0..128");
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
    case BlobVerdict::kLowQuality:
      return "low quality";
    case BlobVerdict::kFaint:
      return "faint";
    case BlobVerdict::kUnfitted:
      return "unfitted";
  }
  return "?";
}

namespace {

// Blobs of every label: the coarse pass finds candidates; one that cannot
// be a marker is dropped (or split by brightness) from its samples; windows
// around the rest are labelled fully and their components measured.
std::vector<std::vector<Blob>> FindBlobs(const cv::Mat& bgr, const ColorLut& lut,
                                         const SegmentOptions& options) {
  const cv::Rect image(0, 0, bgr.cols, bgr.rows);
  const int step = options.coarse_step;
  const size_t n_labels = lut.config().markers.size();
  std::vector<std::vector<Blob>> by_label(n_labels + 1);
  std::vector<Run> runs;
  // Fine windows per label: the whole image at step 1, else each plausible
  // coarse component grown by one step plus the edge margin.
  std::vector<std::vector<cv::Rect>> windows(n_labels + 1);
  BlockMaxima maxima;
  const Pass coarse_pass{image, step, 0, 0, &maxima};
  if (step == 1) {
    windows[0].push_back(image);
  } else {
    for (const Component& c : FindComponents(bgr, lut, coarse_pass, &runs)) {
      const MarkerSpec& spec = lut.config().markers[c.label - 1];
      if (c.n * step * step * 8.0 < spec.min_area_px) continue;  // a speck
      Blob coarse;
      coarse.verdict = CoarseVerdict(c, runs, step, spec, &coarse);
      const bool shape_only = coarse.verdict == BlobVerdict::kNotRound ||
                              (coarse.verdict == BlobVerdict::kElongated && coarse.aspect > 0);
      const bool refine = shape_only && coarse.pixel_count <= options.refine_area_px;
      // A window is labelled pixel by pixel: not for speckle at the value
      // threshold (coarse samples may miss the peak, hence 4 levels slack).
      if ((coarse.verdict == BlobVerdict::kAccepted || refine) &&
          IsFaint(bgr, c, runs, coarse_pass, spec, options, 4)) {
        coarse.verdict = BlobVerdict::kFaint;
        by_label[c.label].push_back(coarse);
        continue;
      }
      if (coarse.verdict != BlobVerdict::kAccepted && !refine) {
        if (!SplitByBrightness(bgr, lut, c, runs, coarse_pass, options, by_label[c.label]))
          by_label[c.label].push_back(coarse);
        continue;
      }
      const int grow = step + options.margin_px;
      windows[c.label].push_back(cv::Rect(cv::Point(c.x0 - grow, c.y0 - grow),
                                          cv::Point(c.x1 + grow + 1, c.y1 + grow + 1)) &
                                 image);
    }
    for (auto& w : windows) MergeOverlapping(w);
  }
  for (size_t label = 0; label <= n_labels; ++label) {
    for (const cv::Rect& roi : windows[label]) {
      const auto components =
          FindComponents(bgr, lut, {roi, 1, static_cast<uint8_t>(label), 0}, &runs);
      for (const Component& c : components) {
        const MarkerSpec& spec = lut.config().markers[c.label - 1];
        // Specks far below min_area are noise; skip them before measuring.
        if (c.n * 4.0 < spec.min_area_px) continue;
        MeasureComponent(bgr, lut, c, runs, roi, options, by_label[c.label]);
      }
    }
  }
  return by_label;
}

// Per marker id: with max_per_id 1, the best plausible blob (by area x
// circularity) unless a second one nearly as big is also plausible (a
// duplicate or a reflection): then nothing. With more, up to max_per_id
// plausible blobs, best quality first.
void Choose(std::vector<Blob>& blobs, int max_per_id, const SegmentOptions& options,
            Segmentation& out) {
  std::vector<Blob*> plausible;
  for (Blob& b : blobs) {
    if (b.verdict == BlobVerdict::kAccepted) plausible.push_back(&b);
  }
  if (max_per_id == 1) {
    std::sort(plausible.begin(), plausible.end(), [](const Blob* a, const Blob* b) {
      return a->pixel_count * a->circularity > b->pixel_count * b->circularity;
    });
    if (plausible.size() >= 2 &&
        plausible[1]->pixel_count >= options.ambiguity_ratio * plausible[0]->pixel_count) {
      for (Blob* b : plausible) b->verdict = BlobVerdict::kAmbiguous;
      plausible.clear();
    }
  } else {
    std::sort(plausible.begin(), plausible.end(),
              [](const Blob* a, const Blob* b) { return a->quality > b->quality; });
  }
  for (size_t i = 0; i < plausible.size(); ++i) {
    if (i >= static_cast<size_t>(max_per_id)) {
      plausible[i]->verdict = BlobVerdict::kOutranked;
      continue;
    }
    const Blob& b = *plausible[i];
    core::MarkerObservation o{b.id, b.u, b.v, b.area_px, {}};
    o.quality = b.quality;
    out.markers.push_back(o);
  }
}

}  // namespace

Segmentation SegmentFrame(const cv::Mat& bgr, const ColorLut& lut, const SegmentOptions& options) {
  STATION_CHECK(bgr.type() == CV_8UC3, "SegmentFrame needs an 8-bit BGR image");
  Segmentation out;
  if (bgr.empty()) return out;
  auto by_label = FindBlobs(bgr, lut, options);
  for (size_t label = 1; label < by_label.size(); ++label) {
    Choose(by_label[label], lut.config().max_per_id, options, out);
    for (Blob& b : by_label[label]) out.blobs.push_back(b);
  }
  // By id; several of one id keep their order (best quality first).
  std::stable_sort(out.markers.begin(), out.markers.end(),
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

// Annotations are white (accepted) or grey (refused) on a black outline:
// no saturation, so they fall in no marker's colour class and the
// dashboard's colour tuner, which thresholds the preview, masks only the
// scene (green and red strokes showed in the green and red masks).
static void DrawOutlined(cv::Mat& out, const std::function<void(cv::Mat&, cv::Scalar, int)>& draw,
                         cv::Scalar colour) {
  draw(out, cv::Scalar(0, 0, 0), 3);
  draw(out, colour, 1);
}

cv::Mat DrawSegmentation(const cv::Mat& bgr, const Segmentation& segmentation,
                         const MarkerConfig& config) {
  const cv::Scalar accepted(255, 255, 255), refused(150, 150, 150);
  cv::Mat out = bgr.clone();
  for (const Blob& b : segmentation.blobs) {
    const MarkerSpec* spec = config.Find(b.id);
    const std::string name = spec ? spec->name : std::to_string(b.id);
    const cv::Point label_at = b.bbox.br() + cv::Point(3, 0);
    if (b.verdict == BlobVerdict::kAccepted) {
      const cv::Point c(cvRound(b.u), cvRound(b.v));
      const int r = cvRound(std::sqrt(b.area_px / CV_PI)) + 4;
      const std::string label = "#" + std::to_string(b.id) + " " + name;
      DrawOutlined(
          out,
          [&](cv::Mat& m, cv::Scalar colour, int width) {
            cv::circle(m, c, r, colour, width, cv::LINE_AA);
            cv::drawMarker(m, c, colour, cv::MARKER_CROSS, 6, width);
            cv::putText(m, label, label_at, cv::FONT_HERSHEY_SIMPLEX, 0.4, colour, width,
                        cv::LINE_AA);
          },
          accepted);
    } else if (b.pixel_count >= (spec ? spec->min_area_px : 0)) {
      const std::string label = "#" + std::to_string(b.id) + " " + ToString(b.verdict);
      DrawOutlined(
          out,
          [&](cv::Mat& m, cv::Scalar colour, int width) {
            cv::rectangle(m, b.bbox, colour, width);
            cv::putText(m, label, label_at, cv::FONT_HERSHEY_SIMPLEX, 0.35, colour, width,
                        cv::LINE_AA);
          },
          refused);
    }
  }
  return out;
}

}  // namespace station::agent
