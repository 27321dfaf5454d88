// The tracking thread.
#include "server/tracking/tracking_pipeline.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <climits>

#include "core/io/clock.h"

namespace station::server::tracking {

core::Status TrackingPipelineOptions::Validate() const {
  if (queue_capacity == 0) return core::Fail("pipeline queue capacity must be > 0");
  STATION_RETURN_IF_ERROR(sync.Validate());
  STATION_RETURN_IF_ERROR(estimator.Validate());
  STATION_RETURN_IF_ERROR(drift.Validate());
  return core::OkStatus();
}

TrackingPipeline::TrackingPipeline(std::vector<core::Camera> cameras, core::ToolDefinition tool,
                                   TrackingPipelineOptions options, PoseSink sink)
    : options_(options), sink_(std::move(sink)) {
  std::vector<size_t> slots(cameras.size());
  for (size_t i = 0; i < slots.size(); ++i) slots[i] = i;
  Change first{std::move(cameras), std::move(slots), options.estimator,
               std::vector<core::ToolDefinition>{std::move(tool)}};
  Apply(first);
}

TrackingPipeline::~TrackingPipeline() { Stop(); }

void TrackingPipeline::Start() {
  std::lock_guard lock(mutex_);
  if (thread_.joinable()) return;
  stopping_ = false;
  thread_ = std::thread([this] { Run(); });
}

void TrackingPipeline::Stop() {
  {
    std::lock_guard lock(mutex_);
    if (!thread_.joinable()) return;
    stopping_ = true;
  }
  cv_.notify_all();
  room_cv_.notify_all();
  thread_.join();
}

void TrackingPipeline::Enqueue(Item item, bool* dropped) {
  {
    std::lock_guard lock(mutex_);
    if (item.kind == Item::Kind::kFrame) {
      ++stats_.frames_in;
      if (queue_.size() >= options_.queue_capacity) {
        // Newest data matters most for a live view: drop the oldest frame.
        for (auto it = queue_.begin(); it != queue_.end(); ++it) {
          if (it->kind == Item::Kind::kFrame) {
            queue_.erase(it);
            ++stats_.frames_dropped;
            if (dropped) *dropped = true;
            break;
          }
        }
      }
    }
    queue_.push_back(std::move(item));
  }
  cv_.notify_one();
}

bool TrackingPipeline::Push(TimedFrame frame) {
  bool dropped = false;
  Enqueue(Item{Item::Kind::kFrame, std::move(frame)}, &dropped);
  return !dropped;
}

void TrackingPipeline::PushWaiting(TimedFrame frame) {
  {
    std::unique_lock lock(mutex_);
    room_cv_.wait(lock, [&] {
      return queue_.size() < options_.queue_capacity || stopping_ || !thread_.joinable();
    });
  }
  Push(std::move(frame));
}

void TrackingPipeline::CameraConnected(size_t camera_index, double fps) {
  TimedFrame f;
  f.camera_index = camera_index;
  Enqueue(Item{Item::Kind::kConnected, std::move(f), fps}, nullptr);
}

void TrackingPipeline::CameraLost(size_t camera_index) {
  TimedFrame f;
  f.camera_index = camera_index;
  Enqueue(Item{Item::Kind::kLost, std::move(f)}, nullptr);
}

void TrackingPipeline::Flush() { Enqueue(Item{Item::Kind::kFlush, {}}, nullptr); }

void TrackingPipeline::SetCalibration(std::vector<core::Camera> cameras, std::vector<size_t> slots,
                                      PoseEstimatorOptions estimator) {
  STATION_CHECK(cameras.size() == slots.size(), "pipeline: one slot per camera");
  auto change = std::make_shared<Change>();
  change->cameras = std::move(cameras);
  change->slots = std::move(slots);
  change->estimator = std::move(estimator);
  Enqueue(Item{Item::Kind::kChange, {}, 0, std::move(change)}, nullptr);
}

void TrackingPipeline::SetTool(core::ToolDefinition tool) { SetTools({std::move(tool)}); }

void TrackingPipeline::SetTools(std::vector<core::ToolDefinition> tools) {
  STATION_CHECK(!tools.empty(), "pipeline: at least one tool");
  auto change = std::make_shared<Change>();
  change->tools = std::move(tools);
  Enqueue(Item{Item::Kind::kChange, {}, 0, std::move(change)}, nullptr);
}

std::optional<size_t> TrackingPipeline::DenseIndex(size_t slot) const {
  return slot < dense_of_slot_.size() ? dense_of_slot_[slot] : std::nullopt;
}

void TrackingPipeline::Apply(const Change& change) {
  // Sets pending under the old calibration are posed with it.
  if (sync_) Emit(sync_->Flush());
  std::vector<core::ToolDefinition> tools = change.tools ? *change.tools : estimator_->tools();
  if (!change.cameras) {
    // Copies: emplace destroys the old estimator before building the new one.
    std::vector<core::Camera> cameras = estimator_->cameras();
    const PoseEstimatorOptions options = estimator_->options();
    estimator_.emplace(std::move(cameras), std::move(tools), options);
    return;
  }
  dense_of_slot_.clear();
  for (size_t i = 0; i < change.slots.size(); ++i) {
    if (dense_of_slot_.size() <= change.slots[i]) dense_of_slot_.resize(change.slots[i] + 1);
    dense_of_slot_[change.slots[i]] = i;
  }
  sync_.emplace(change.cameras->size(), options_.sync);
  estimator_.emplace(*change.cameras, std::move(tools), change.estimator);
  // Residuals are measured against the new calibration's from now on.
  drift_watch_.emplace(*change.cameras, options_.drift);
  PublishDrift();
  // Cameras already connected are waited for at once.
  for (const auto& [slot, fps] : live_slots_) {
    if (auto dense = DenseIndex(slot)) sync_->MarkLive(*dense, core::SteadyNowUs(), fps);
  }
  std::lock_guard lock(mutex_);
  ++stats_.calibrations;
}

void TrackingPipeline::SetDriftSink(DriftSink sink) { drift_sink_ = std::move(sink); }

std::vector<CameraDrift> TrackingPipeline::drift() const {
  std::lock_guard lock(mutex_);
  return drift_;
}

void TrackingPipeline::AddTap(std::shared_ptr<FrameSetTap> tap) {
  std::lock_guard lock(taps_mutex_);
  taps_.push_back(std::move(tap));
}

void TrackingPipeline::RemoveTap(const FrameSetTap* tap) {
  std::lock_guard lock(taps_mutex_);
  std::erase_if(taps_, [tap](const auto& t) { return t.get() == tap; });
}

// Publishes the watch's state; tells the sink which cameras' flags changed
// (by name: a new calibration may order its cameras differently).
void TrackingPipeline::PublishDrift() {
  std::vector<CameraDrift> state = drift_watch_->State();
  std::vector<CameraDrift> before;
  {
    std::lock_guard lock(mutex_);
    before.swap(drift_);
    drift_ = state;
  }
  std::vector<size_t> changed;
  for (size_t i = 0; i < state.size(); ++i) {
    auto old = std::find_if(before.begin(), before.end(),
                            [&](const CameraDrift& d) { return d.name == state[i].name; });
    const bool was = old != before.end() && old->drifting;
    if (was != state[i].drifting) changed.push_back(i);
  }
  // A camera that left the calibration while drifting stops drifting too.
  for (const auto& old : before) {
    const bool kept = std::any_of(state.begin(), state.end(),
                                  [&](const CameraDrift& d) { return d.name == old.name; });
    if (!kept && old.drifting) {
      CameraDrift gone = old;
      gone.drifting = false;
      state.push_back(gone);
      changed.push_back(state.size() - 1);
    }
  }
  if (changed.empty() || !drift_sink_) return;
  try {
    drift_sink_(state, changed);
  } catch (const std::exception& e) {
    spdlog::error("tracking: drift sink failed: {}", e.what());
  }
}

void TrackingPipeline::WatchDrift(const FrameSet& set, const core::PoseMessage& pose,
                                  const EstimateDetails& details) {
  if (!pose.visible) return;
  const auto before = drift_watch_->Drifting();
  drift_watch_->Add(set.t_us, details.camera_residuals);
  // The live residuals are read by REST at any time; publish them a few
  // times a second, and at once when a flag changes.
  if (drift_watch_->Drifting() != before || set.t_us - drift_published_us_ >= 250'000) {
    drift_published_us_ = set.t_us;
    PublishDrift();
  }
}

void TrackingPipeline::OfferToTaps(const FrameSet& set) {
  std::lock_guard lock(taps_mutex_);
  if (taps_.empty()) return;
  FrameSet named = set;
  const auto& cameras = estimator_->cameras();
  for (auto& f : named.frames) {
    if (f.camera_index < cameras.size()) f.frame.camera = cameras[f.camera_index].name();
  }
  for (const auto& tap : taps_) tap->Offer(named);
}

TrackingPipelineStats TrackingPipeline::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

void TrackingPipeline::Emit(std::vector<FrameSet> sets) {
  for (const auto& set : sets) {
    std::vector<EstimateDetails> details;
    std::vector<core::PoseMessage> poses = estimator_->Estimate(set, &details);
    for (size_t i = 0; i < poses.size(); ++i) WatchDrift(set, poses[i], details[i]);
    OfferToTaps(set);
    {
      std::lock_guard lock(mutex_);
      for (const auto& pose : poses) {
        ++stats_.poses_out;
        if (pose.visible) ++stats_.poses_visible;
      }
      stats_.sync = sync_->stats();
    }
    for (auto& pose : poses) {
      // A sink that throws is a bug in the sink; contain it to this pose so
      // tracking goes on (the thread boundary is the last place to catch).
      try {
        sink_(std::move(pose), set);
      } catch (const std::exception& e) {
        spdlog::error("tracking: pose sink failed: {}", e.what());
      }
    }
  }
}

void TrackingPipeline::Run() {
  std::deque<Item> batch;
  for (;;) {
    bool stop = false;
    {
      std::unique_lock lock(mutex_);
      const int64_t deadline = sync_->NextDeadlineUs();
      auto has_work = [&] { return stopping_ || !queue_.empty(); };
      if (deadline == INT64_MAX) {
        cv_.wait(lock, has_work);
      } else {
        const int64_t wait_us = deadline - core::SteadyNowUs();
        if (wait_us > 0) cv_.wait_for(lock, std::chrono::microseconds(wait_us), has_work);
      }
      batch.swap(queue_);
      stop = stopping_;
    }
    room_cv_.notify_all();
    for (auto& item : batch) Process(item);
    batch.clear();
    Emit(sync_->Poll(core::SteadyNowUs()));
    if (stop) {
      Emit(sync_->Flush());
      return;
    }
  }
}

void TrackingPipeline::Process(Item& item) {
  switch (item.kind) {
    case Item::Kind::kFrame: {
      auto dense = DenseIndex(item.frame.camera_index);
      if (!dense) {
        std::lock_guard lock(mutex_);
        ++stats_.frames_uncalibrated;
        return;
      }
      item.frame.camera_index = *dense;
      // The frame's own receipt is "now" for the synchroniser: a set must
      // not time out while its missing frames already wait in this batch
      // (the thread may lag behind under load). Real time is used by the
      // Poll after the batch, once the queue is drained.
      const int64_t receipt_us = item.frame.receipt_us;
      Emit(sync_->Add(std::move(item.frame), receipt_us));
      return;
    }
    case Item::Kind::kConnected:
      live_slots_[item.frame.camera_index] = item.fps;
      if (auto dense = DenseIndex(item.frame.camera_index))
        sync_->MarkLive(*dense, core::SteadyNowUs(), item.fps);
      return;
    case Item::Kind::kLost:
      live_slots_.erase(item.frame.camera_index);
      if (auto dense = DenseIndex(item.frame.camera_index)) {
        sync_->MarkLost(*dense);
        Emit(sync_->Poll(core::SteadyNowUs()));
      }
      return;
    case Item::Kind::kFlush:
      Emit(sync_->Flush());
      return;
    case Item::Kind::kChange:
      Apply(*item.change);
      return;
  }
}

}  // namespace station::server::tracking
