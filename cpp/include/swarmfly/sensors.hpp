// Sensor simulation of B worlds x N UAVs: UVDAR mutual perception, IMU, VIO feature tracks,
// velocity messages and the target sensor. The models are those of the NumPy reference
// classes in swarmfly/sim/sensors.py (and the UVDAR sampling of swarmfly.sim.runner);
// docs/model/sim.md describes them. One SensorSuite holds every agent's sensor state and
// produces one period's sensor frame per sense() call, with no allocation per row (its
// buffers are reused) and a cell-list pair search, so cost and memory grow with the number
// of pairs in range, never with N^2.
//
// Randomness: one xoshiro256++ stream per sensor (seeded through splitmix64 from a uint64),
// so the same seeds give bit-identical frames, independent of the other sensors' settings.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <utility>
#include <vector>

#include "swarmfly/cell_grid.hpp"

namespace swarmfly {

// ------------------------------------------------------------------------------ RNG
/// splitmix64: expands one uint64 seed into the xoshiro state.
inline std::uint64_t splitmix64(std::uint64_t& x) {
  std::uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

/// Ziggurat tables of the standard normal (Marsaglia & Tsang 2000, 128 layers, in Doornik's
/// 2005 formulation): layer i covers [0, x[i]); r[i] = x[i+1] / x[i].
struct ZigguratTables {
  static constexpr int kLayers = 128;
  static constexpr double kR = 3.442619855899;       ///< start of the tail
  static constexpr double kV = 9.91256303526217e-3;  ///< area of each layer
  double x[kLayers + 1];
  double r[kLayers];
  ZigguratTables();
};
/// The tables (built once).
const ZigguratTables& ziggurat_tables();

/// xoshiro256++ (Blackman & Vigna) with the samplers the sensor models need.
class Rng {
 public:
  explicit Rng(std::uint64_t seed = 0) : zt_(&ziggurat_tables()) { reseed(seed); }
  void reseed(std::uint64_t seed) {
    std::uint64_t x = seed;
    for (auto& w : s_) w = splitmix64(x);
  }
  std::uint64_t next() {
    const std::uint64_t result = rotl(s_[0] + s_[3], 23) + s_[0];
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }
  /// f(copy of this generator), keeping the copy's state: the same stream as f(*this), but
  /// no pointer to *this escapes into an out-of-line sampler, so that the state of a local
  /// Rng in a hot loop can stay in registers.
  template <typename F>
  auto on_copy(F&& f) {
    Rng r(*this);
    const auto x = f(r);
    *this = r;
    return x;
  }
  /// Uniform on [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  /// Standard normal (128-layer ziggurat: one 64-bit draw in ~99 % of the calls).
  double normal() {
    const std::uint64_t bits = next();
    const double u = 2.0 * (static_cast<double>(bits >> 11) * 0x1.0p-53) - 1.0;
    const auto i = static_cast<int>(bits & 0x7F);  // low bits: unused by u
    if (std::abs(u) < zt_->r[i]) return u * zt_->x[i];
    return on_copy([u, i](Rng& r) { return r.normal_edge(u, i); });
  }
  /// Gamma(shape k, scale 1) for k >= 1 (Marsaglia & Tsang).
  double gamma(double k);
  /// Student-t with `dof` > 2 degrees of freedom.
  double student_t(double dof);
  /// Exact Binomial(n, p) by inversion: from 0 when n min(p, 1-p) < kModalMean, else by a
  /// search from the mode (cost O(sqrt(n p (1-p)))). log_p = log(p) and log_1mp =
  /// log(1 - p) when the caller has them (NaN: computed here).
  std::int64_t binomial(std::int64_t n, double p,
                        double log_p = std::numeric_limits<double>::quiet_NaN(),
                        double log_1mp = std::numeric_limits<double>::quiet_NaN());
  static constexpr double kModalMean = 8.0;

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  double normal_edge(double u, int i);  ///< the ziggurat's wedges and tail
  const ZigguratTables* zt_;
  std::uint64_t s_[4]{};
};

/// The constants of a Binomial(n, p) draw that do not depend on n: the sampler draws the
/// count of the rarer outcome, q = min(p, 1 - p), and flips it back when p > 0.5.
struct BinomialSetup {
  bool flip = false;
  double q = 0.0;
  double lq = 0.0;  ///< log(1 - q)
  double s = 0.0;   ///< q / (1 - q)
  BinomialSetup() = default;
  /// log_p, log_1mp: log(p) and log(1 - p), or NaN (computed here when needed).
  BinomialSetup(double p, double log_p, double log_1mp);
};

/// Binomial(n, p) for one fixed p: the same draws and values as Rng::binomial(n, p, log(p),
/// log1p(-p)) (bit-identical), with the per-n exponential of the sampler (the mode's
/// probability, or (1-p)^n for inversion) tabulated once for n <= n_max.
class BinomialTable {
 public:
  BinomialTable() = default;  ///< p = 0
  BinomialTable(double p, std::int64_t n_max);
  std::int64_t operator()(Rng& rng, std::int64_t n) const;

 private:
  double p_ = 0.0;
  double log_p_ = 0.0, log_1mp_ = 0.0;
  BinomialSetup setup_;
  std::int64_t chunk_ = 1;
  std::vector<double> value_;       ///< per n: P(mode) (modal branch) or (1-q)^n (inversion)
  std::vector<std::int64_t> mode_;  ///< per n: the mode (modal branch)
};

// ------------------------------------------------------------------------------ params
/// Smallest uvdar.min_range [m] (swarmfly.sim.sensors.UVDAR_MIN_RANGE_LO): the measured
/// distance, at which the claimed covariance is evaluated, is at least min_range, so the
/// relative sigmas (>= 2.2e-16 per metre) claim a variance far from underflow.
constexpr double kUvdarMinRangeLo = 0.01;
/// Largest ratio of the two claimed UVDAR variances (radial, lateral): the smaller is raised
/// to the larger / this (swarmfly.sim.sensors.UVDAR_CLAIM_CONDITION_MAX). A thinner ellipse,
/// rotated into L, rounds to an indefinite R; realistic sensors come nowhere near it
/// (the defaults' largest, a single marker's, is about 4,100).
constexpr double kClaimConditionMax = 1e12;
/// Largest vio.max_features (swarmfly.sim.sensors.VIO_FEATURES_MAX): the birth draws'
/// table has max_features + 1 entries.
constexpr int kVioFeaturesMax = 100000;
/// Smallest sigma of the sensor models, the double epsilon [m, or per metre]
/// (swarmfly.sim.sensors.UVDAR_SIGMA_MIN).
constexpr double kSigmaMin = 2.220446049250313e-16;

/// UVDAR relative-position sensor (defaults and meaning: swarmfly.sim.sensors.UvdarParams).
struct UvdarParams {
  double rate_hz = 10.0;           ///< output rate [Hz]
  double fov_deg = 320.0;          ///< horizontal field of view centred on the heading [deg]
  double max_range = 30.0;         ///< detection range [m]
  double min_range = 0.5;          ///< closer than this the markers leave the image [m]
  double p_three_markers = 0.5;    ///< P(three markers face the camera), else two
  double p_marker_miss = 0.05;     ///< each marker missed independently
  double p_dropout = 0.03;         ///< whole detection lost
  double p_false = 0.005;          ///< row replaced by an outlier anywhere in FOV and range
  double radial_rel_3 = 0.10;      ///< 3 markers: radial sigma / d
  double lateral_rel_3 = 0.012;    ///< 3 markers: lateral sigma / d
  double radial_rel_2 = 0.20;      ///< 2 markers: radial sigma / d
  double lateral_abs_2 = 0.4;      ///< 2 markers: lateral sigma [m]
  double distance_guess_1 = 13.0;  ///< 1 marker: the distance reported [m]
  double radial_sigma_1 = 10.0;    ///< 1 marker: the radial sigma claimed [m]
  double radial_bias_rel = 0.0;    ///< systematic radial error / d
  bool non_gaussian = false;       ///< Student-t errors scaled to the same sigma
  double t_dof = 3.0;              ///< degrees of freedom of the Student-t option (> 2)
  double claim_scale = 1.0;        ///< claimed covariance = model covariance * claim_scale
  void validate() const;
};

/// Lateral accelerometer (swarmfly.sim.sensors.ImuParams).
struct ImuParams {
  double noise_density = 0.08;       ///< [m/s^2/sqrt(Hz)]
  double bias_random_walk = 4e-5;    ///< [m/s^3/sqrt(Hz)]
  double bias_initial_sigma = 0.02;  ///< [m/s^2]
  double rate_hz = 100.0;            ///< samples averaged per period: round(rate dt)
  void validate() const;
};

/// VIO feature-track model (swarmfly.sim.sensors.VioParams; defaults: the "grass" preset).
struct VioParams {
  double capacity = 270.0;         ///< features detectable at rest
  double blur_speed = 12.0;        ///< speed dividing the detectable features by e [m/s]
  double texture_loss_rate = 0.2;  ///< per-track loss hazard [1/s]
  double sudden_loss_rate = 0.02;  ///< sudden-loss events [1/s]
  int max_features = 200;          ///< C_f
  int min_features = 5;            ///< failed below this count
  double birth_fraction = 0.5;     ///< fraction of the deficit detected per frame
  double footprint = 8.0;          ///< along-track footprint [m]
  double sudden_loss_fraction = 0.6;
  double reinit_time = 1.0;  ///< [s] at or above min_features before ok again
  double vel_noise = 0.03;   ///< [m/s] at full quality
  double acc_noise = 0.15;   ///< [m/s^2] at full quality
  double bias_rw = 0.01;     ///< velocity-bias random walk [m/s/sqrt(s)]
  double bias_tau = 20.0;    ///< Gauss-Markov correlation time [s]
  double quality_floor = 0.05;
  void validate() const;
};

/// Velocity messages (swarmfly.sim.sensors.CommParams).
struct CommParams {
  bool enabled = false;
  double rate_hz = 10.0;
  double p_loss = 0.05;
  double latency = 0.05;  ///< [s] after the send instant; stamped with the payload's t_prev
  double max_range = std::numeric_limits<double>::infinity();  ///< radio range [m]
  void validate() const;
};

/// Target relative-position sensor (swarmfly.sim.sensors.TargetSensorParams).
struct TargetSensorParams {
  double sigma0 = 0.3;
  double sigma_rel = 0.02;
  double max_range = std::numeric_limits<double>::infinity();
  double p_miss = 0.0;
  void validate() const;
};

/// All sensors, plus the speed bound that sizes the UVDAR pair search.
struct SensorParams {
  UvdarParams uvdar;
  ImuParams imu;
  VioParams vio;
  CommParams comm;
  TargetSensorParams target;
  /// Largest UAV speed [m/s]: pairs are searched within max_range + 2 v_max dt at the end
  /// of the period so that every pair in range at a sample instant inside it is found.
  double v_max = 8.0;
  void validate() const;
};

/// One uint64 seed per random stream.
struct SensorSeeds {
  std::uint64_t uvdar = 1, phase = 2, imu = 3, vio = 4, comm = 5, target = 6;
  /// Six seeds expanded from one (splitmix64).
  static SensorSeeds from_seed(std::uint64_t seed);
};

// ------------------------------------------------------------------------------ I/O
/// The world truth of one period (t_prev, t], flat C-order arrays of B x N agents.
struct WorldView {
  double t_prev = 0.0, t = 0.0;
  const double* p = nullptr;             ///< (B,N,2) at t
  const double* p_prev = nullptr;        ///< (B,N,2) at t_prev
  const double* v = nullptr;             ///< (B,N,2) at t
  const double* heading = nullptr;       ///< (B,N) at t
  const double* heading_prev = nullptr;  ///< (B,N) at t_prev
  const double* acc_mean = nullptr;      ///< (B,N,2) mean over the period
  const double* v_send = nullptr;        ///< (B,N,2) payload of the messages (own v estimate)
  const double* target_p = nullptr;      ///< (B,2) target positions, nullptr: no target
};

/// Per-agent outputs, written to caller-owned flat arrays (B*N*dim entries each).
struct AgentOutputs {
  double* imu_acc = nullptr;          ///< (B,N,2)
  double* vio_p = nullptr;            ///< (B,N,2)
  double* vio_v = nullptr;            ///< (B,N,2)
  double* vio_a = nullptr;            ///< (B,N,2)
  std::int32_t* vio_count = nullptr;  ///< (B,N)
  double* vio_age_sum = nullptr;      ///< (B,N)
  bool* vio_ok = nullptr;             ///< (B,N)
  double* target_z = nullptr;         ///< (B,N,2)
  double* target_R = nullptr;         ///< (B,N,2,2)
  bool* target_seen = nullptr;        ///< (B,N)
};

/// Storage for the truth a SensorSuite reads, for C++ callers (the simulation passes its
/// NumPy arrays instead): B*N agents, zero-initialised, no target.
struct WorldBuffers {
  std::vector<double> p, p_prev, v, heading, heading_prev, acc_mean, v_send;
  explicit WorldBuffers(std::size_t bn)
      : p(2 * bn),
        p_prev(2 * bn),
        v(2 * bn),
        heading(bn),
        heading_prev(bn),
        acc_mean(2 * bn),
        v_send(2 * bn) {}
  /// The period (t_prev, t] over these buffers.
  WorldView view(double t_prev, double t) const {
    WorldView w;
    w.t_prev = t_prev;
    w.t = t;
    w.p = p.data();
    w.p_prev = p_prev.data();
    w.v = v.data();
    w.heading = heading.data();
    w.heading_prev = heading_prev.data();
    w.acc_mean = acc_mean.data();
    w.v_send = v_send.data();
    return w;
  }
};

/// Storage for the per-agent outputs of a SensorSuite, for C++ callers: B*N agents.
struct AgentOutputBuffers {
  std::vector<double> imu_acc, vio_p, vio_v, vio_a, vio_age_sum, target_z, target_R;
  std::vector<std::int32_t> vio_count;
  std::unique_ptr<bool[]> vio_ok, target_seen;  // not std::vector<bool>: AgentOutputs wants bool*
  explicit AgentOutputBuffers(std::size_t bn)
      : imu_acc(2 * bn),
        vio_p(2 * bn),
        vio_v(2 * bn),
        vio_a(2 * bn),
        vio_age_sum(bn),
        target_z(2 * bn),
        target_R(4 * bn),
        vio_count(bn),
        vio_ok(new bool[bn]()),
        target_seen(new bool[bn]()) {}
  AgentOutputs out() {
    return AgentOutputs{imu_acc.data(),   vio_p.data(),       vio_v.data(), vio_a.data(),
                        vio_count.data(), vio_age_sum.data(), vio_ok.get(), target_z.data(),
                        target_R.data(),  target_seen.get()};
  }
};

/// std::allocator whose value-initialisation leaves trivial types uninitialised: a row
/// buffer grown by resize() is written before it is read, so zero-filling it would be wasted.
template <typename T>
struct RowAllocator : std::allocator<T> {
  template <typename U>
  struct rebind {
    using other = RowAllocator<U>;
  };
  RowAllocator() = default;
  template <typename U>
  RowAllocator(const RowAllocator<U>&) noexcept {}  // NOLINT: converting, as std::allocator
  template <typename U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;  // default-, not value-initialised
  }
  template <typename U, typename... A>
  void construct(U* p, A&&... a) {
    ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
  }
};
/// A row buffer: a std::vector that resize() grows without zero-filling.
template <typename T>
using RowVector = std::vector<T, RowAllocator<T>>;

/// UVDAR rows of one period, sorted by (world, observer, time, observed). The buffers keep
/// their largest size across periods (no zero-filling per period): only the first size()
/// rows are this period's.
struct UvdarRows {
  RowVector<std::int32_t> world, observer, observed;
  RowVector<double> t;
  RowVector<double> z;   ///< 2 per row
  RowVector<double> R;   ///< 4 per row (row-major 2x2)
  std::size_t rows = 0;  ///< rows of this period
  std::size_t size() const { return rows; }
  void clear();
};

/// Messages delivered in one period, in the order sent. Like UvdarRows, the buffers keep
/// their largest size: only the first size() rows are this period's.
struct CommRows {
  RowVector<std::int32_t> world, receiver, sender;
  RowVector<double> t;
  RowVector<double> v;   ///< 2 per row
  std::size_t rows = 0;  ///< rows of this period
  std::size_t size() const { return rows; }
  void clear();
};

/// One UVDAR detection attempt of a pair (the sensor model of Uvdar.measure).
struct UvdarSample {
  bool visible = false;
  double z[2] = {0.0, 0.0};
  double R[4] = {0.0, 0.0, 0.0, 0.0};
};

/// UVDAR measurement of one true relative position `rel` seen from `heading` (the model
/// of swarmfly.sim.sensors.Uvdar.measure, one row).
UvdarSample uvdar_measure(const UvdarParams& p, Rng& rng, double rel_x, double rel_y,
                          double heading);

/// All ordered pairs (i, j), i != j, of one world's N agents (positions xy interleaved)
/// within `radius` (inf: all pairs), sorted by (i, j). A cell list above a few dozen agents.
class PairSearch {
 public:
  void run(const double* p, int n, double radius, std::vector<std::int32_t>& pair_i,
           std::vector<std::int32_t>& pair_j);
  /// The pairs of run() grouped by their first agent, without listing them: f(i, js, n_js)
  /// for each agent i, by increasing index, for which want(i) holds and some agent lies within
  /// radius; js are those n_js agents by increasing index (valid during the call). Agents not
  /// wanted are not searched; want(i) is called once per agent, just before f(i) (so it may
  /// leave per-agent values for f). run() is this with every agent wanted.
  template <typename Want, typename F>
  void for_each(const double* p, int n, double radius, Want&& want, F&& f) {
    if (n <= 1) return;
    nbr_.resize(static_cast<std::size_t>(n));
    const double r2 = radius * radius;
    const bool all_pairs = dense(n, radius);
    if (!all_pairs) grid_.build(p, n, radius);
    for (int i = 0; i < n; ++i) {
      if (!want(i)) continue;
      const std::size_t m =
          all_pairs ? neighbours_dense(p, n, i, r2, nbr_.data()) : neighbours_cells(p, i, r2);
      if (m > 0) f(i, static_cast<const std::int32_t*>(nbr_.data()), m);
    }
  }
  /// True when the search tests all pairs (no cell list): few agents or an infinite radius.
  static bool dense(int n, double radius) { return !std::isfinite(radius) || n <= kDenseMax; }
  static constexpr int kDenseMax = 48;
  /// The all-pairs test for one agent i: the agents j != i within sqrt(r2) of it, by
  /// increasing index, written to out (room for n); returns their count. Branch-free.
  static std::size_t neighbours_dense(const double* p, int n, int i, double r2, std::int32_t* out) {
    const double xi = p[2 * i], yi = p[2 * i + 1];
    std::size_t m = 0;
    for (int j = 0; j < n; ++j) {
      const double dx = p[2 * j] - xi, dy = p[2 * j + 1] - yi;
      out[m] = j;
      m += (j != i && dx * dx + dy * dy <= r2) ? 1 : 0;
    }
    return m;
  }

 private:
  /// The cell-list test for one agent i (grid_ built for p): as neighbours_dense, into nbr_.
  std::size_t neighbours_cells(const double* p, int i, double r2);

  CellGrid grid_;
  std::vector<std::int32_t> nbr_;
};

// ------------------------------------------------------------------------------ suite
/// Sensor state of B worlds x N agents and the per-period sensor simulation.
class SensorSuite {
 public:
  SensorSuite(int n_worlds, int n_agents, const SensorParams& params, const SensorSeeds& seeds);

  /// Simulate the sensors over (view.t_prev, view.t]: UVDAR rows and messages go to uvdar()
  /// and comm() (valid until the next call), per-agent outputs to `out`.
  void sense(const WorldView& view, const AgentOutputs& out);

  const UvdarRows& uvdar() const { return uvdar_; }
  const CommRows& comm() const { return comm_; }
  /// Move this period's rows out into `uvdar` and `comm` (their buffers, not copies; the
  /// previous contents of the two are dropped), leaving uvdar() and comm() empty. The next
  /// sense() allocates buffers of the capacity the released ones had, without zero-filling,
  /// so a caller that hands every period's rows on (the Python binding: they become the
  /// frame's arrays) never copies them.
  void release_rows(UvdarRows& uvdar, CommRows& comm);
  int n_worlds() const { return B_; }
  int n_agents() const { return N_; }
  const SensorParams& params() const { return prm_; }
  /// Phase of each observer's 10 Hz sampling instants, (B,N) [s].
  const std::vector<double>& uvdar_phase() const { return uvdar_phase_; }
  /// Phase of each sender's broadcast instants, (B,N) [s].
  const std::vector<double>& comm_phase() const { return comm_phase_; }
  /// Current IMU bias, (B,N,2).
  const std::vector<double>& imu_bias() const { return imu_bias_; }
  /// Current VIO velocity bias, (B,N,2).
  const std::vector<double>& vio_bias() const { return vio_bias_; }

 private:
  void sense_uvdar(const WorldView& v);
  void grow_rows(std::size_t n);  ///< grow the UVDAR row buffers to hold n rows
  void grow_comm(std::size_t n);  ///< grow the message row buffers to hold n rows
  void sense_imu(const WorldView& v, double* out);
  void sense_vio(const WorldView& v, const AgentOutputs& out);
  void sense_comm(const WorldView& v);
  void sense_target(const WorldView& v, const AgentOutputs& out);

  struct Pending {
    double arrival;
    std::int32_t world, receiver, sender;
    double t, vx, vy;
  };

  int B_, N_;
  SensorParams prm_;
  Rng r_uvdar_, r_imu_, r_vio_, r_comm_, r_target_;
  std::vector<double> uvdar_phase_, comm_phase_;
  std::vector<double> imu_bias_;
  std::vector<std::int32_t> vio_count_;
  std::vector<double> vio_age_sum_, vio_p_, vio_bias_, vio_good_for_;
  std::vector<std::uint8_t> vio_ok_;
  std::vector<Pending> pending_;
  UvdarRows uvdar_;
  CommRows comm_;
  // row capacities before the last release_rows() (0: none), regrown at the next sense()
  std::size_t uvdar_capacity_ = 0, comm_capacity_ = 0;
  PairSearch search_;
  std::vector<std::uint8_t> fires_;
  std::vector<double> k_hi_;
  BinomialTable vio_birth_;  ///< Binomial(deficit, birth_fraction)
};

}  // namespace swarmfly
