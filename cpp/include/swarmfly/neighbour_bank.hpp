// The bank of neighbour Kalman filters: the paper's "Data collector" (eq:model .. eq:pred).
// One linear Kalman filter per observed UAV, keyed by an integer id.
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

#include "swarmfly/kalman.hpp"

namespace swarmfly {

/// Parameters of every filter of a bank.
struct NeighbourFilterParams {
  /// Diagonal of Q as a rate (units^2 per second) for [x, y, vx, vy, ax, ay]; eq:pred adds
  /// diag(process_noise) * dt.
  Vec6 process_noise = (Vec6() << 0.01, 0.01, 0.1, 0.1, 2.0, 2.0).finished();
  /// Diagonal of P when a track is created (position entries are replaced by the first
  /// measurement's R).
  Vec6 initial_covariance = (Vec6() << 1.0, 1.0, 9.0, 9.0, 4.0, 4.0).finished();
  /// A track without a position update for longer than this (s) is dropped.
  double timeout = 2.0;
  /// A velocity stamped at most this much (s) before its track's stamp is applied there,
  /// retrodicted (late_velocity_innovation); an older one is rejected (OutOfOrder). The
  /// retrodiction leaves out the correlation of the interval's noise with the state, which
  /// grows with the lag: with every velocity this late, the average NEES of a 6-state track
  /// is 6.0 / 6.2 / 6.6 / 6.9 / 8.0 at 0.05 / 0.1 / 0.2 / 0.3 / 0.5 s (6 if consistent;
  /// docs/model/bank.md). Default 0.2 s, two control periods; 0: none is applied. A lag
  /// above it by at most kStampTolerance (max_velocity_lag + |track stamp|) still passes: the
  /// rounding of stamps built by adding periods.
  double max_velocity_lag = 0.2;
  /// Mahalanobis gate: an update whose NIS exceeds the chi-square(2) quantile of this
  /// probability is rejected and counted. No value: no gate.
  std::optional<double> gate_probability = 0.9999;

  /// Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

/// What happened to one measurement.
enum class UpdateStatus : std::int8_t {
  Applied = 0,     ///< predicted to its stamp and corrected (a late velocity: at the track's)
  Created = 1,     ///< first position measurement of an id: a track was created
  Gated = 2,       ///< NIS beyond the gate: rejected, state unchanged (except prediction)
  OutOfOrder = 3,  ///< a position older than the track's stamp, or a velocity older by more
                   ///< than the timeout: rejected, state unchanged
  NoTrack = 4,     ///< velocity measurement of an id without a track: ignored
};

struct UpdateResult {
  UpdateStatus status;
  double nis;  ///< normalized innovation squared; NaN when not computed
};

struct BankStats {
  std::uint64_t updates = 0;   ///< applied corrections
  std::uint64_t created = 0;   ///< tracks created
  std::uint64_t gated = 0;     ///< measurements rejected by the gate
  std::uint64_t rejected = 0;  ///< out-of-order measurements rejected
  std::uint64_t late = 0;      ///< late velocities applied at the track's stamp (in updates)
  std::uint64_t dropped = 0;   ///< tracks dropped after the timeout
  std::uint64_t no_track = 0;  ///< velocity measurements without a track
};

struct Track {
  std::int64_t id;
  double t;                ///< stamp of the state
  double t_last_position;  ///< stamp of the last applied position measurement
  Vec6 x;
  Mat6 P;
};

class NeighbourBank {
 public:
  explicit NeighbourBank(const NeighbourFilterParams& params = {});

  /// Predict every track to time t and drop the tracks that timed out by t.
  /// Throws if t is not finite or earlier than a previous predict().
  void predict(double t);

  /// Relative position measurement (h_p = 1 of eq:meas_matrix). Creates the track of a
  /// new id. z in metres, R its 2x2 covariance.
  UpdateResult update_position(std::int64_t id, double t, const Vec2& z, const Mat2& R);
  /// Velocity measurement (h_v = 1), communicated or estimated.
  UpdateResult update_velocity(std::int64_t id, double t, const Vec2& z, const Mat2& R);
  /// Either of the two, by the observed rows.
  UpdateResult update(std::int64_t id, double t, Observed rows, const Vec2& z, const Mat2& R);
  /// update() without its argument checks, for a caller that has validated t, z and R
  /// (t and z finite, R finite and at most 1e150 in magnitude, symmetric and positive
  /// definite: check_covariance2) and passes rows Position
  /// or Velocity: the onboard stack validates its whole frame once. Same result as update().
  UpdateResult update_unchecked(std::int64_t id, double t, Observed rows, const Vec2& z,
                                const Mat2& R) {
    return update_unchecked(id, t, rows, z, R, find(id));
  }
  /// The same for a caller that has just looked the id up: `found` must be find(id), with no
  /// change to the bank in between (the onboard stack reads a track's prior before its
  /// update: one search per row, not two).
  UpdateResult update_unchecked(std::int64_t id, double t, Observed rows, const Vec2& z,
                                const Mat2& R, const Track* found);

  /// Predict the track `found` (find(id) of an id with a track, non-null) to t >= its stamp,
  /// in place, and return it: the prior of a measurement at t. No check, no timeout and no
  /// counter; update_unchecked(id, t, ..., found) afterwards finds the track at t and does
  /// not predict it again, so the pair is bit for bit update_unchecked alone. For the onboard
  /// stack, which reads each neighbour's prior before its update: its position block is then
  /// read off the track instead of computed a second time (predicted_position_covariance).
  const Track& predict_track_unchecked(const Track* found, double t) {
    Track& tr = *const_cast<Track*>(found);  // one of tracks_ (find's result)
    advance(tr, t);
    return tr;
  }

  std::vector<std::int64_t> ids() const;
  bool contains(std::int64_t id) const { return find(id) != nullptr; }
  /// The track of id, nullptr when there is none (never throws). The tracks are sorted by id:
  /// a linear scan while the bank is small (a UAV tracks a handful of neighbours, for which a
  /// few sequential comparisons beat a binary search's arithmetic on 368-byte strides; the
  /// onboard stack looks a track up per UVDAR row and message), a binary search beyond.
  const Track* find(std::int64_t id) const {
    constexpr std::size_t kLinearMax = 16;
    if (tracks_.size() <= kLinearMax) {
      for (const Track& tr : tracks_)
        if (tr.id >= id) return tr.id == id ? &tr : nullptr;
      return nullptr;
    }
    auto it = std::lower_bound(tracks_.begin(), tracks_.end(), id,
                               [](const Track& a, std::int64_t b) { return a.id < b; });
    return (it != tracks_.end() && it->id == id) ? &*it : nullptr;
  }
  /// The track of id; throws std::out_of_range when there is none.
  const Track& track(std::int64_t id) const;
  const std::vector<Track>& tracks() const { return tracks_; }
  std::size_t size() const { return tracks_.size(); }
  const BankStats& stats() const { return stats_; }
  const NeighbourFilterParams& params() const { return params_; }
  void reset();

 private:
  /// The prediction of eq:pred of one track to t, when t is past its stamp (the one place a
  /// track is predicted: predict, update_unchecked and predict_track_unchecked).
  void advance(Track& tr, double t) const {
    if (t > tr.t) {
      swarmfly::predict(tr.x, tr.P, params_.process_noise, t - tr.t);
      tr.t = t;
    }
  }

  NeighbourFilterParams params_;
  double gate_ = 0.0;  ///< NIS threshold; <= 0 means no gate
  double time_ = -std::numeric_limits<double>::infinity();
  std::vector<Track> tracks_;  ///< sorted by id (few tracks: contiguous beats a map)
  BankStats stats_;
};

/// Where replay() writes its history; row i is the track of uav_id[i] just after
/// measurement i (NaN when that id has no track). Any pointer may be null to skip it.
struct ReplayOutput {
  double* state = nullptr;        ///< n x 6, row-major
  double* covariance = nullptr;   ///< n x 6 x 6, row-major
  double* nis = nullptr;          ///< n
  std::int8_t* status = nullptr;  ///< n, UpdateStatus
};

/// A whole time-ordered measurement log run through one fresh bank (structure of arrays).
/// kind[i]: 0 position, 1 velocity. z: n x 2 row-major, R: n x 2 x 2 row-major.
/// Returns the bank's counters.
BankStats replay(const NeighbourFilterParams& params, std::size_t n, const double* t,
                 const std::int64_t* uav_id, const std::int8_t* kind, const double* z,
                 const double* R, const ReplayOutput& out);

}  // namespace swarmfly
