// Owning storage of one SensorFrameView of the onboard stack: the stack's C++ test and its
// benchmark build their scenes in it. view() points into the vectors (bool fields are kept
// as char, one byte each like bool).
#pragma once

#include <cstdint>
#include <vector>

#include "swarmfly/stack.hpp"

namespace swarmfly::test_support {

struct StackFrame {
  double t = 0.0;
  std::vector<std::int32_t> obs_world, obs_observer, obs_observed;
  std::vector<double> obs_t, obs_z, obs_R;
  std::vector<double> imu_acc, vio_p, vio_v, vio_a, vio_age_sum;
  std::vector<std::int32_t> vio_count;
  std::vector<char> vio_ok;  // bool storage
  std::vector<std::int32_t> comm_world, comm_receiver, comm_sender;
  std::vector<double> comm_t, comm_v;
  std::vector<double> goal_L, target_z, target_R;
  std::vector<char> target_seen;

  SensorFrameView view() const {
    SensorFrameView f;
    f.t = t;
    f.n_obs = obs_world.size();
    f.obs_world = obs_world.data();
    f.obs_observer = obs_observer.data();
    f.obs_observed = obs_observed.data();
    f.obs_t = obs_t.data();
    f.obs_z = obs_z.data();
    f.obs_R = obs_R.data();
    f.imu_acc = imu_acc.data();
    f.vio_p = vio_p.data();
    f.vio_v = vio_v.data();
    f.vio_a = vio_a.data();
    f.vio_count = vio_count.data();
    f.vio_age_sum = vio_age_sum.data();
    f.vio_ok = reinterpret_cast<const bool*>(vio_ok.data());
    f.n_comm = comm_world.size();
    f.comm_world = comm_world.data();
    f.comm_receiver = comm_receiver.data();
    f.comm_sender = comm_sender.data();
    f.comm_t = comm_t.data();
    f.comm_v = comm_v.data();
    f.goal_L = goal_L.data();
    f.target_z = target_z.data();
    f.target_R = target_R.data();
    f.target_seen = reinterpret_cast<const bool*>(target_seen.data());
    return f;
  }
};

}  // namespace swarmfly::test_support
