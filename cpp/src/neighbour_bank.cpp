#include "swarmfly/neighbour_bank.hpp"

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>

#include "swarmfly/check.hpp"

namespace swarmfly {

void NeighbourFilterParams::validate() const {
  check_variances("process_noise", process_noise, false);
  check_variances("initial_covariance", initial_covariance, true);
  check_positive("timeout", timeout);
  check_nonnegative("max_velocity_lag", max_velocity_lag);  // 0: no late velocity applied
  check_period("max_velocity_lag", max_velocity_lag);
  check_gate_probability(gate_probability);
}

NeighbourBank::NeighbourBank(const NeighbourFilterParams& params) : params_(params) {
  params_.validate();
  gate_ = gate_threshold(params_.gate_probability);
}

void NeighbourBank::predict(double t) {
  check_time_stamp("t", t);
  if (t < time_)
    fail("t", "must not decrease between predict() calls: " + fmt(t) + " < " + fmt(time_));
  time_ = t;
  const std::size_t before = tracks_.size();
  tracks_.erase(
      std::remove_if(tracks_.begin(), tracks_.end(),
                     [&](const Track& tr) { return t - tr.t_last_position > params_.timeout; }),
      tracks_.end());
  stats_.dropped += before - tracks_.size();
  for (Track& tr : tracks_) advance(tr, t);
}

UpdateResult NeighbourBank::update_position(std::int64_t id, double t, const Vec2& z,
                                            const Mat2& R) {
  return update(id, t, Observed::Position, z, R);
}

UpdateResult NeighbourBank::update_velocity(std::int64_t id, double t, const Vec2& z,
                                            const Mat2& R) {
  return update(id, t, Observed::Velocity, z, R);
}

UpdateResult NeighbourBank::update(std::int64_t id, double t, Observed rows, const Vec2& z,
                                   const Mat2& R) {
  check_time_stamp("t", t);
  // Within 1e150 as every input of the core: z = 1e300 had given an inf NIS, applied.
  check_magnitude("z", z);
  check_covariance2("R", R);
  // Any value but these two: an Observed cast from 5 had read past the track.
  if (rows != Observed::Position && rows != Observed::Velocity)
    fail("rows", "the neighbour model observes Position (0) or Velocity (2), got " +
                     std::to_string(static_cast<int>(rows)));
  return update_unchecked(id, t, rows, z, R);
}

UpdateResult NeighbourBank::update_unchecked(std::int64_t id, double t, Observed rows,
                                             const Vec2& z, const Mat2& R, const Track* found) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  Track* tr = const_cast<Track*>(found);  // one of tracks_ (find's result)
  if (tr != nullptr && t - tr->t_last_position > params_.timeout) {
    // Timed out before this measurement: the old estimate is no longer trusted.
    tracks_.erase(tracks_.begin() + (tr - tracks_.data()));
    ++stats_.dropped;
    tr = nullptr;
  }
  if (tr == nullptr) {
    if (rows != Observed::Position) {
      ++stats_.no_track;
      return {UpdateStatus::NoTrack, kNaN};
    }
    Track fresh{id, t, t, Vec6::Zero(), params_.initial_covariance.asDiagonal()};
    fresh.x.head<2>() = z;
    fresh.P.topLeftCorner<2, 2>() = R;
    auto it = std::lower_bound(tracks_.begin(), tracks_.end(), id,
                               [](const Track& a, std::int64_t b) { return a.id < b; });
    tracks_.insert(it, fresh);
    ++stats_.created;
    return {UpdateStatus::Created, kNaN};
  }
  if (t < tr->t) {
    // A velocity that arrived after the track moved on (a message that reaches the stack in a
    // later control period than its stamp's, where every track was predicted to the frame in
    // between) is applied at the track's stamp, retrodicted (late_velocity_innovation); most
    // of the default flight's messages (50-83 % over seeds 0-3) had been discarded here. A
    // position, or a velocity later than max_velocity_lag, is not. The bound admits the
    // rounding of stamps built by adding periods (two periods late had come out 0.2 + 1 ulp
    // against the default 0.2 in most periods): kStampTolerance of the lag and of the stamp.
    const double lag = tr->t - t;
    if (rows != Observed::Velocity || lag > stamp_bound(params_.max_velocity_lag, tr->t)) {
      ++stats_.rejected;
      return {UpdateStatus::OutOfOrder, kNaN};
    }
    Mat62T<double> PHt;
    const Innovation<double> in =
        late_velocity_innovation(tr->x, tr->P, params_.process_noise, lag, z, R, PHt);
    if (gate_ > 0.0 && in.nis > gate_) {
      ++stats_.gated;
      return {UpdateStatus::Gated, in.nis};
    }
    correct_late(tr->x, tr->P, PHt, in);
    ++stats_.updates;
    ++stats_.late;
    return {UpdateStatus::Applied, in.nis};
  }
  advance(*tr, t);
  const Innovation<double> in = innovation(tr->x, tr->P, rows, z, R);
  if (gate_ > 0.0 && in.nis > gate_) {
    ++stats_.gated;
    return {UpdateStatus::Gated, in.nis};
  }
  correct(tr->x, tr->P, rows, in);
  if (rows == Observed::Position) tr->t_last_position = t;
  ++stats_.updates;
  return {UpdateStatus::Applied, in.nis};
}

std::vector<std::int64_t> NeighbourBank::ids() const {
  std::vector<std::int64_t> out;
  out.reserve(tracks_.size());
  for (const Track& tr : tracks_) out.push_back(tr.id);
  return out;
}

const Track& NeighbourBank::track(std::int64_t id) const {
  const Track* tr = find(id);
  if (tr == nullptr) throw std::out_of_range("uav_id: no track for id " + std::to_string(id));
  return *tr;
}

void NeighbourBank::reset() {
  tracks_.clear();
  stats_ = {};
  time_ = -std::numeric_limits<double>::infinity();
}

BankStats replay(const NeighbourFilterParams& params, std::size_t n, const double* t,
                 const std::int64_t* uav_id, const std::int8_t* kind, const double* z,
                 const double* R, const ReplayOutput& out) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  NeighbourBank bank(params);
  for (std::size_t i = 0; i < n; ++i) {
    if (kind[i] != 0 && kind[i] != 1)
      fail("kind", "must be 0 (position) or 1 (velocity), got " + std::to_string(kind[i]) +
                       " at row " + std::to_string(i));
    const Vec2 zi(z[2 * i], z[2 * i + 1]);
    Mat2 Ri;
    Ri << R[4 * i], R[4 * i + 1], R[4 * i + 2], R[4 * i + 3];
    UpdateResult r;
    try {
      r = bank.update(uav_id[i], t[i], kind[i] == 0 ? Observed::Position : Observed::Velocity, zi,
                      Ri);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string(e.what()) + " (at row " + std::to_string(i) + ")");
    }
    if (out.nis) out.nis[i] = r.nis;
    if (out.status) out.status[i] = static_cast<std::int8_t>(r.status);
    const Track* tr = r.status == UpdateStatus::NoTrack ? nullptr : &bank.track(uav_id[i]);
    if (out.state) {
      double* row = out.state + 6 * i;
      for (int j = 0; j < 6; ++j) row[j] = tr ? tr->x(j) : kNaN;
    }
    if (out.covariance) {
      double* row = out.covariance + 36 * i;
      if (tr) {
        Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>> P(row);
        P = tr->P;
      } else {
        std::fill(row, row + 36, kNaN);
      }
    }
  }
  return bank.stats();
}

}  // namespace swarmfly
