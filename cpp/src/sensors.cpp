// Sensor simulation (see sensors.hpp). Every model follows its NumPy reference in
// swarmfly/sim/sensors.py line by line; the comments name the differences that are only
// in the order of the random draws (each draw is independent, so the distributions agree).
#include "swarmfly/sensors.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include "swarmfly/check.hpp"

namespace swarmfly {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;

/// Wrap to [-pi, pi) as numpy's (a + pi) % (2 pi) - pi does.
double wrap_pi(double a) {
  double x = a + kPi;
  if (!(x >= 0.0 && x < kTwoPi)) x = std::fmod(x, kTwoPi);  // fmod(x, 2 pi) = x inside
  if (x < 0.0) x += kTwoPi;
  return x - kPi;
}

/// sin and cos; by their Taylor series (exact to rounding) for |a| < 0.1, the usual
/// lateral error of a row, where the series' remainder is below 1e-18.
void sincos_small(double a, double& s, double& c) {
  if (std::abs(a) >= 0.1) {
    s = std::sin(a);
    c = std::cos(a);
    return;
  }
  const double a2 = a * a;
  s = a + a * a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0 + a2 * (1.0 / 362880.0))));
  c = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 +
                                                  a2 * (1.0 / 40320.0 + a2 * (-1.0 / 3628800.0)))));
}

/// Bernoulli(p) as one comparison of a raw 64-bit draw with t = p 2^64: P = t / 2^64, which
/// is p exactly for p >= 2^-11 (a double's 53-bit mantissa fits in 64 bits) and within
/// 2^-64 of it below (finer than a 53-bit uniform). No draw for p = 0 or 1.
class Threshold {
 public:
  explicit Threshold(double p)
      : t_(p > 0.0 && p < 1.0 ? static_cast<std::uint64_t>(std::ldexp(p, 64)) : 0),
        draw_(p > 0.0 && p < 1.0),
        always_(p >= 1.0) {}
  bool operator()(Rng& r) const { return draw_ ? r.next() < t_ : always_; }

 private:
  std::uint64_t t_;
  bool draw_, always_;
};

/// The UVDAR model's Bernoulli thresholds.
struct UvdarThresholds {
  Threshold p_false, p_dropout, p_three, p_miss;
  explicit UvdarThresholds(const UvdarParams& p)
      : p_false(p.p_false),
        p_dropout(p.p_dropout),
        p_three(p.p_three_markers),
        p_miss(p.p_marker_miss) {}
};

void check_probability(const char* field, double v) {
  check_range(field, v, 0.0, 1.0);
}
}  // namespace

// ------------------------------------------------------------------------------ RNG
ZigguratTables::ZigguratTables() {
  double f = std::exp(-0.5 * kR * kR);
  x[0] = kV / f;
  x[1] = kR;
  x[kLayers] = 0.0;
  for (int i = 2; i < kLayers; ++i) {
    x[i] = std::sqrt(-2.0 * std::log(kV / x[i - 1] + f));
    f = std::exp(-0.5 * x[i] * x[i]);
  }
  for (int i = 0; i < kLayers; ++i) r[i] = x[i + 1] / x[i];
}

const ZigguratTables& ziggurat_tables() {
  static const ZigguratTables z;
  return z;
}

double Rng::normal_edge(double u, int i) {
  const ZigguratTables& zt = *zt_;
  for (;;) {
    if (std::abs(u) < zt.r[i]) return u * zt.x[i];
    if (i == 0) {  // the tail beyond kR (Marsaglia's method)
      double x = 0.0, y = 0.0;
      do {
        x = std::log(1.0 - uniform()) / ZigguratTables::kR;
        y = std::log(1.0 - uniform());
      } while (-2.0 * y < x * x);
      return u < 0.0 ? x - ZigguratTables::kR : ZigguratTables::kR - x;
    }
    const double x = u * zt.x[i];
    const double f0 = std::exp(-0.5 * (zt.x[i] * zt.x[i] - x * x));
    const double f1 = std::exp(-0.5 * (zt.x[i + 1] * zt.x[i + 1] - x * x));
    if (f1 + uniform() * (f0 - f1) < 1.0) return x;
    const std::uint64_t bits = next();  // rejected: a new draw
    u = 2.0 * (static_cast<double>(bits >> 11) * 0x1.0p-53) - 1.0;
    i = static_cast<int>(bits & 0x7F);
  }
}

double Rng::gamma(double k) {
  const double d = k - 1.0 / 3.0;
  const double c = 1.0 / std::sqrt(9.0 * d);
  for (;;) {
    const double x = normal();
    double v = 1.0 + c * x;
    if (v <= 0.0) continue;
    v = v * v * v;
    const double u = uniform();
    if (u < 1.0 - 0.0331 * x * x * x * x) return d * v;
    if (std::log(u) < 0.5 * x * x + d * (1.0 - v + std::log(v))) return d * v;
  }
}

namespace {
/// 1 / x for x < 1024 and log(x!) for x <= 1024: the binomial samplers' tables.
constexpr int kReciprocals = 1024;
struct BinomialTables {
  double inv[kReciprocals];
  double log_fact[kReciprocals + 1];
  BinomialTables() {
    inv[0] = 0.0;
    for (int x = 1; x < kReciprocals; ++x) inv[x] = 1.0 / x;
    for (int x = 0; x <= kReciprocals; ++x) log_fact[x] = std::lgamma(x + 1.0);
  }
};
const BinomialTables& binomial_tables() {
  static const BinomialTables t;
  return t;
}
double log_factorial(const BinomialTables& bt, std::int64_t x) {
  return x <= kReciprocals ? bt.log_fact[x] : std::lgamma(static_cast<double>(x) + 1.0);
}
double reciprocal(const BinomialTables& bt, std::int64_t x) {
  return x < kReciprocals ? bt.inv[x] : 1.0 / static_cast<double>(x);
}
}  // namespace

double Rng::student_t(double dof) {
  return normal() / std::sqrt(2.0 * gamma(0.5 * dof) / dof);
}

namespace {
bool binomial_modal_branch(const BinomialSetup& b, std::int64_t n) {
  return static_cast<double>(n) * b.q >= Rng::kModalMean;
}
std::int64_t binomial_mode(const BinomialSetup& b, std::int64_t n) {
  return static_cast<std::int64_t>(std::floor(static_cast<double>(n + 1) * b.q));
}
/// P(X = mode) from the log-factorial table, log_q = log(q).
double binomial_mode_probability(const BinomialTables& bt, const BinomialSetup& b, std::int64_t n,
                                 double log_q) {
  const std::int64_t m = binomial_mode(b, n);
  return std::exp(log_factorial(bt, n) - log_factorial(bt, m) - log_factorial(bt, n - m) +
                  static_cast<double>(m) * log_q + static_cast<double>(n - m) * b.lq);
}
/// Trials per inversion chunk.
std::int64_t binomial_chunk(const BinomialSetup& b) {
  return std::max<std::int64_t>(1, static_cast<std::int64_t>(std::floor(-50.0 / b.lq)));
}
/// (1 - q)^m, the probability of 0 in a chunk of m trials.
double binomial_zero_probability(const BinomialSetup& b, std::int64_t m) {
  return std::exp(static_cast<double>(m) * b.lq);
}

/// Inversion by a search from the mode m (Kemp's modal search), f_m = P(X = m): the support
/// is walked in a fixed order, the mode first and then always the more probable of the two
/// values next to the walked interval, and u ~ U(0,1) is spent along it. Any fixed order of
/// the support is an exact inversion; this one takes O(sqrt(n q (1-q))) steps instead of
/// inversion's O(n q).
std::int64_t binomial_modal(Rng& rng, const BinomialTables& bt, const BinomialSetup& b,
                            std::int64_t n, std::int64_t m, double f_m) {
  const double s = b.s;
  const double inv_s = 1.0 / s;
  const bool flip = b.flip;
  for (;;) {
    double u = rng.uniform();
    if (u < f_m) return flip ? n - m : m;
    u -= f_m;
    std::int64_t lo = m, hi = m;  // walked: [lo, hi]
    // probabilities of lo - 1 and hi + 1 (-1: none left on that side)
    double f_lo =
        lo > 0 ? f_m * static_cast<double>(lo) * reciprocal(bt, n - lo + 1) * inv_s : -1.0;
    double f_hi = hi < n ? f_m * static_cast<double>(n - hi) * reciprocal(bt, hi + 1) * s : -1.0;
    for (;;) {
      if (f_lo < 0.0 && f_hi < 0.0) break;  // rounding left u > 0 at the end: draw again
      if (f_hi >= f_lo) {
        ++hi;
        if (u < f_hi) return flip ? n - hi : hi;
        u -= f_hi;
        f_hi = hi < n ? f_hi * static_cast<double>(n - hi) * reciprocal(bt, hi + 1) * s : -1.0;
      } else {
        --lo;
        if (u < f_lo) return flip ? n - lo : lo;
        u -= f_lo;
        f_lo = lo > 0 ? f_lo * static_cast<double>(lo) * reciprocal(bt, n - lo + 1) * inv_s : -1.0;
      }
    }
  }
}

/// Inversion from 0 (Kachitvichyanukul & Schmeiser's BINV) on chunks small enough that
/// (1-q)^m stays far above underflow; a sum of binomials with the same q is binomial.
/// zero_n = (1 - q)^n when the caller has it and n <= chunk (NaN: computed here).
std::int64_t binomial_inversion(Rng& rng, const BinomialTables& bt, const BinomialSetup& b,
                                std::int64_t n, std::int64_t chunk, double zero_n) {
  const double s = b.s;
  std::int64_t total = 0;
  for (std::int64_t left = n; left > 0;) {
    const std::int64_t m = std::min(left, chunk);
    left -= m;
    const double a = static_cast<double>(m + 1) * s;
    const double r0 = m == n && !std::isnan(zero_n) ? zero_n : binomial_zero_probability(b, m);
    for (;;) {
      double r = r0;
      double u = rng.uniform();
      std::int64_t x = 0;
      while (u > r && x <= m) {
        u -= r;
        ++x;
        r *= (x < kReciprocals ? a * bt.inv[x] : a / static_cast<double>(x)) - s;
      }
      if (x <= m) {
        total += x;
        break;
      }  // rounding ran past m: draw again (practically never)
    }
  }
  return b.flip ? n - total : total;
}
}  // namespace

BinomialSetup::BinomialSetup(double p, double log_p, double log_1mp)
    : flip(p > 0.5), q(flip ? 1.0 - p : p) {
  // log(1 - q), from the caller when it knows it without a log
  const double given = flip ? log_p : log_1mp;
  lq = std::isnan(given) ? std::log1p(-q) : given;
  s = q / (1.0 - q);
}

std::int64_t Rng::binomial(std::int64_t n, double p, double log_p, double log_1mp) {
  if (n <= 0 || !(p > 0.0)) return 0;
  if (p >= 1.0) return n;
  const BinomialSetup b(p, log_p, log_1mp);
  const BinomialTables& bt = binomial_tables();
  if (binomial_modal_branch(b, n)) {
    const double given_q = b.flip ? log_1mp : log_p;
    const double log_q = std::isnan(given_q) ? std::log(b.q) : given_q;
    return binomial_modal(*this, bt, b, n, binomial_mode(b, n),
                          binomial_mode_probability(bt, b, n, log_q));
  }
  return binomial_inversion(*this, bt, b, n, binomial_chunk(b),
                            std::numeric_limits<double>::quiet_NaN());
}

BinomialTable::BinomialTable(double p, std::int64_t n_max) : p_(p) {
  check_range("BinomialTable.p", p, 0.0, 1.0);
  if (n_max < 0) fail("BinomialTable.n_max", "must be >= 0, got " + std::to_string(n_max));
  if (!(p > 0.0 && p < 1.0)) return;  // no draws
  log_p_ = std::log(p);
  log_1mp_ = std::log1p(-p);
  setup_ = BinomialSetup(p, log_p_, log_1mp_);
  const BinomialTables& bt = binomial_tables();
  const double log_q = setup_.flip ? log_1mp_ : log_p_;
  chunk_ = binomial_chunk(setup_);
  value_.resize(static_cast<std::size_t>(n_max) + 1);
  for (std::int64_t n = 0; n <= n_max; ++n) {
    double& v = value_[static_cast<std::size_t>(n)];
    if (binomial_modal_branch(setup_, n)) {
      mode_.resize(value_.size(), 0);
      v = binomial_mode_probability(bt, setup_, n, log_q);
      mode_[static_cast<std::size_t>(n)] = binomial_mode(setup_, n);
    } else {
      v = n <= chunk_ ? binomial_zero_probability(setup_, n)
                      : std::numeric_limits<double>::quiet_NaN();
    }
  }
}

std::int64_t BinomialTable::operator()(Rng& rng, std::int64_t n) const {
  if (n <= 0 || !(p_ > 0.0)) return 0;
  if (p_ >= 1.0) return n;
  const auto k = static_cast<std::size_t>(n);
  if (k >= value_.size()) return rng.binomial(n, p_, log_p_, log_1mp_);
  const BinomialTables& bt = binomial_tables();
  if (binomial_modal_branch(setup_, n))
    return binomial_modal(rng, bt, setup_, n, mode_[k], value_[k]);
  return binomial_inversion(rng, bt, setup_, n, chunk_, value_[k]);
}

// ------------------------------------------------------------------------------ params
void UvdarParams::validate() const {
  check_positive("uvdar.rate_hz", rate_hz);
  check_positive("uvdar.fov_deg", fov_deg);
  check_range("uvdar.fov_deg", fov_deg, 0.0, 360.0);
  check_positive("uvdar.max_range", max_range);
  // The claimed covariance is evaluated at the measured distance, which min_range floors:
  // at 0 it had been 0 (a 3-marker row's R of zero, refused by the stack as not positive
  // definite).
  check_range("uvdar.min_range", min_range, kUvdarMinRangeLo, max_range);
  check_probability("uvdar.p_three_markers", p_three_markers);
  check_probability("uvdar.p_marker_miss", p_marker_miss);
  check_probability("uvdar.p_dropout", p_dropout);
  check_probability("uvdar.p_false", p_false);
  check_positive("uvdar.radial_rel_3", radial_rel_3);
  check_positive("uvdar.lateral_rel_3", lateral_rel_3);
  check_positive("uvdar.radial_rel_2", radial_rel_2);
  check_positive("uvdar.lateral_abs_2", lateral_abs_2);
  check_positive("uvdar.distance_guess_1", distance_guess_1);
  check_positive("uvdar.radial_sigma_1", radial_sigma_1);
  check_positive("uvdar.claim_scale", claim_scale);
  check_finite("uvdar.radial_bias_rel", radial_bias_rel);
  if (!(radial_bias_rel >= -0.9))
    fail("uvdar.radial_bias_rel", "must be >= -0.9, got " + fmt(radial_bias_rel));
  check_finite("uvdar.t_dof", t_dof);
  if (!(t_dof > 2.0)) fail("uvdar.t_dof", "must be > 2, got " + fmt(t_dof));
}

void ImuParams::validate() const {
  check_nonnegative("imu.noise_density", noise_density);
  check_nonnegative("imu.bias_random_walk", bias_random_walk);
  check_nonnegative("imu.bias_initial_sigma", bias_initial_sigma);
  check_positive("imu.rate_hz", rate_hz);
  // The Python dataclass's bounds (beyond them the "IMU" is no acceleration sensor), here
  // for C++ users and core objects changed after construction.
  check_at_most_plain("imu.noise_density", noise_density, 10.0);
  check_at_most_plain("imu.bias_random_walk", bias_random_walk, 1.0);
  check_at_most_plain("imu.bias_initial_sigma", bias_initial_sigma, 10.0);
}

void VioParams::validate() const {
  check_nonnegative("vio.capacity", capacity);
  check_positive("vio.blur_speed", blur_speed);
  check_nonnegative("vio.texture_loss_rate", texture_loss_rate);
  check_nonnegative("vio.sudden_loss_rate", sudden_loss_rate);
  // At most kVioFeaturesMax: the birth draws' table has max_features + 1 entries per agent
  // kind (2**31 - 1 had asked for ~16 GiB); a VIO tracker holds hundreds.
  if (max_features < 1 || max_features > kVioFeaturesMax)
    fail("vio.max_features", "must lie in [1, " + std::to_string(kVioFeaturesMax) + "], got " +
                                 std::to_string(max_features));
  if (min_features < 0)
    fail("vio.min_features", "must be >= 0, got " + std::to_string(min_features));
  check_positive("vio.footprint", footprint);
  check_positive("vio.bias_tau", bias_tau);
  check_positive("vio.quality_floor", quality_floor);
  check_probability("vio.birth_fraction", birth_fraction);
  check_probability("vio.sudden_loss_fraction", sudden_loss_fraction);
  check_nonnegative("vio.reinit_time", reinit_time);
  check_nonnegative("vio.vel_noise", vel_noise);
  check_nonnegative("vio.acc_noise", acc_noise);
  check_nonnegative("vio.bias_rw", bias_rw);
  // The Python dataclass's bounds, as the IMU's: the noise scales up to 1 / quality_floor
  // (at most 1000x), and beyond these the "VIO" is no velocity sensor.
  if (min_features > max_features)
    fail("vio.min_features", "must be <= vio.max_features (" + std::to_string(max_features) +
                                 "), got " + std::to_string(min_features));
  if (!(quality_floor >= 1e-3))
    fail("vio.quality_floor", "must be >= 0.001, got " + fmt(quality_floor));
  check_at_most_plain("vio.quality_floor", quality_floor, 1.0);
  check_at_most_plain("vio.vel_noise", vel_noise, 10.0);
  check_at_most_plain("vio.acc_noise", acc_noise, 10.0);
  check_at_most_plain("vio.bias_rw", bias_rw, 1.0);
}

void CommParams::validate() const {
  check_positive("comm.rate_hz", rate_hz);
  check_probability("comm.p_loss", p_loss);
  check_nonnegative("comm.latency", latency);
  if (!(max_range > 0.0)) fail("comm.max_range", "must be > 0, got " + fmt(max_range));
}

void TargetSensorParams::validate() const {
  // From the double epsilon, as the UVDAR sigmas: 1e-160 had squared to an R of zero.
  if (!(sigma0 >= kSigmaMin && sigma0 <= 1e3))
    fail("target_sensor.sigma0", "must lie in [2.2e-16, 1000] m, got " + fmt(sigma0));
  check_nonnegative("target_sensor.sigma_rel", sigma_rel);
  if (!(max_range > 0.0)) fail("target_sensor.max_range", "must be > 0, got " + fmt(max_range));
  check_probability("target_sensor.p_miss", p_miss);
}

void SensorParams::validate() const {
  uvdar.validate();
  imu.validate();
  vio.validate();
  comm.validate();
  target.validate();
  check_nonnegative("v_max", v_max);
}

SensorSeeds SensorSeeds::from_seed(std::uint64_t seed) {
  std::uint64_t x = seed;
  SensorSeeds s;
  s.uvdar = splitmix64(x);
  s.phase = splitmix64(x);
  s.imu = splitmix64(x);
  s.vio = splitmix64(x);
  s.comm = splitmix64(x);
  s.target = splitmix64(x);
  return s;
}

void UvdarRows::clear() {
  rows = 0;
}

void CommRows::clear() {
  rows = 0;
}

// ------------------------------------------------------------------------------ UVDAR
namespace {
/// The UVDAR model of one row, with the observer's heading given as its angle `psi` and
/// unit vector (cpsi, spsi), and cos_fov = cos(fov / 2 + 1e-12) (-2: no blind spot).
/// The bearing is kept as a unit vector (no atan2): the measured bearing is the true one
/// turned by the lateral error.
[[gnu::always_inline]] inline UvdarSample measure_row(const UvdarParams& p,
                                                      const UvdarThresholds& th, Rng& rng,
                                                      double rx, double ry, double psi, double cpsi,
                                                      double spsi, double cos_fov) {
  UvdarSample out;
  const double d = std::sqrt(rx * rx + ry * ry);
  const double inv_d = 1.0 / std::max(d, 1e-9);
  double ux = 1.0, uy = 0.0;  // atan2(0, 0) = 0
  if (d > 0.0) {
    ux = rx * inv_d;
    uy = ry * inv_d;
  }
  double d_meas = 0.0, c = 1.0, s = 0.0;  // measured distance and bearing (unit vector)
  int seen = 2;
  if (th.p_false(rng)) {  // an outlier anywhere in the field of view and range
    const double half = p.fov_deg * (kPi / 180.0) / 2.0;
    d_meas = rng.uniform(p.min_range, p.max_range);
    const double b = psi + rng.uniform(-half, half);
    c = std::cos(b);
    s = std::sin(b);
  } else {
    const bool in_fov = ux * cpsi + uy * spsi >= cos_fov;
    const bool in_range = d <= p.max_range && d >= p.min_range;
    if (!in_fov || !in_range || th.p_dropout(rng)) return out;
    const bool three = th.p_three(rng);
    seen = three ? 3 : 2;  // markers facing the camera, before misses
    for (int k = 0, n = seen; k < n; ++k) seen -= th.p_miss(rng) ? 1 : 0;
    if (seen < 1) return out;
    const auto unit = [&] {
      if (!p.non_gaussian) return rng.normal();
      const double dof = p.t_dof;
      return rng.on_copy([dof](Rng& r) { return r.student_t(dof); }) * std::sqrt((dof - 2.0) / dof);
    };
    double turn = 0.0;
    if (seen == 1) {  // bearing only, at the guessed distance
      d_meas = p.distance_guess_1;
      turn = p.lateral_rel_3 * unit();
    } else {
      const double sr = seen >= 3 ? p.radial_rel_3 * d : p.radial_rel_2 * d;
      const double sl = seen >= 3 ? p.lateral_rel_3 * d : p.lateral_abs_2;
      const double n_r = unit();
      const double n_l = unit();
      d_meas = std::max(d * (1.0 + p.radial_bias_rel) + sr * n_r, p.min_range);
      turn = sl * n_l * inv_d;
    }
    double ct = 0.0, st = 0.0;
    sincos_small(turn, st, ct);
    c = ux * ct - uy * st;
    s = ux * st + uy * ct;
  }
  // claimed covariance at the measured distance
  double cr = 0.0, cl = 0.0;
  if (seen >= 3) {
    cr = p.radial_rel_3 * d_meas;
    cl = p.lateral_rel_3 * d_meas;
  } else if (seen == 2) {
    cr = p.radial_rel_2 * d_meas;
    cl = p.lateral_abs_2;
  } else {
    cr = p.radial_sigma_1;
    cl = p.lateral_rel_3 * p.distance_guess_1;
  }
  double vr = p.claim_scale * (cr * cr), vl = p.claim_scale * (cl * cl);
  // At most kClaimConditionMax between the two: a thinner ellipse, rotated, rounds to an
  // indefinite R (a 2-marker row with radial_rel_2 = 1e-12 had been refused by the stack).
  const double floor = std::max(vr, vl) / kClaimConditionMax;
  vr = std::max(vr, floor);
  vl = std::max(vl, floor);
  out.visible = true;
  out.z[0] = d_meas * c;
  out.z[1] = d_meas * s;
  out.R[0] = vr * c * c + vl * s * s;
  out.R[3] = vr * s * s + vl * c * c;
  out.R[1] = out.R[2] = (vr - vl) * c * s;
  return out;
}

double cos_fov(const UvdarParams& p) {
  const double half = p.fov_deg * (kPi / 180.0) / 2.0 + 1e-12;
  return half >= kPi ? -2.0 : std::cos(half);
}
}  // namespace

UvdarSample uvdar_measure(const UvdarParams& p, Rng& rng, double rel_x, double rel_y,
                          double heading) {
  return measure_row(p, UvdarThresholds(p), rng, rel_x, rel_y, heading, std::cos(heading),
                     std::sin(heading), cos_fov(p));
}

// ------------------------------------------------------------------------------ pairs
void PairSearch::run(const double* p, int n, double radius, std::vector<std::int32_t>& pair_i,
                     std::vector<std::int32_t>& pair_j) {
  pair_i.clear();
  pair_j.clear();
  for_each(
      p, n, radius, [](int) { return true; },
      [&](int i, const std::int32_t* js, std::size_t m) {
        pair_i.insert(pair_i.end(), m, i);
        pair_j.insert(pair_j.end(), js, js + m);
      });
}

std::size_t PairSearch::neighbours_cells(const double* p, int i, double r2) {
  const auto nx = static_cast<int>(grid_.nx), ny = static_cast<int>(grid_.ny);
  const double xi = p[2 * i], yi = p[2 * i + 1];
  const auto c = static_cast<int>(grid_.cell_of[static_cast<std::size_t>(i)]);
  const int cx = c % nx, cy = c / nx;
  std::int32_t* out = nbr_.data();
  std::size_t m = 0;
  for (int gy = std::max(0, cy - 1); gy <= std::min(ny - 1, cy + 1); ++gy)
    for (int gx = std::max(0, cx - 1); gx <= std::min(nx - 1, cx + 1); ++gx) {
      const auto g = static_cast<std::size_t>(gx + nx * gy);
      for (int k = grid_.start[g]; k < grid_.start[g + 1]; ++k) {
        const int j = grid_.agent[static_cast<std::size_t>(k)];
        if (j == i) continue;
        const double dx = p[2 * j] - xi, dy = p[2 * j + 1] - yi;
        if (dx * dx + dy * dy <= r2) out[m++] = j;
      }
    }
  std::sort(out, out + m);
  return m;
}

// ------------------------------------------------------------------------------ suite
SensorSuite::SensorSuite(int n_worlds, int n_agents, const SensorParams& params,
                         const SensorSeeds& seeds)
    : B_(n_worlds),
      N_(n_agents),
      prm_(params),
      r_uvdar_(seeds.uvdar),
      r_imu_(seeds.imu),
      r_vio_(seeds.vio),
      r_comm_(seeds.comm),
      r_target_(seeds.target) {
  if (n_worlds < 1) fail("n_worlds", "must be >= 1, got " + std::to_string(n_worlds));
  if (n_agents < 1) fail("n_agents", "must be >= 1, got " + std::to_string(n_agents));
  prm_.validate();
  if (prm_.comm.enabled && !std::isfinite(prm_.comm.max_range) && n_agents > 1000)
    fail("comm.max_range", "set a finite radio range for " + std::to_string(n_agents) +
                               " UAVs (all-pairs messaging grows as N^2)");
  const auto bn = static_cast<std::size_t>(B_) * static_cast<std::size_t>(N_);
  Rng r_phase(seeds.phase);
  uvdar_phase_.resize(bn);
  for (double& x : uvdar_phase_) x = r_phase.uniform(0.0, 1.0 / prm_.uvdar.rate_hz);
  comm_phase_.resize(bn);
  for (double& x : comm_phase_) x = r_comm_.uniform(0.0, 1.0 / prm_.comm.rate_hz);
  imu_bias_.resize(2 * bn);
  for (double& x : imu_bias_) x = prm_.imu.bias_initial_sigma * r_imu_.normal();
  const VioParams& vp = prm_.vio;
  const int cap = static_cast<int>(std::min(vp.capacity, static_cast<double>(vp.max_features)));
  vio_count_.assign(bn, cap);
  vio_age_sum_.assign(bn, 0.0);
  vio_p_.assign(2 * bn, 0.0);
  vio_bias_.assign(2 * bn, 0.0);
  const bool ok = cap >= vp.min_features;
  vio_ok_.assign(bn, ok ? 1 : 0);
  vio_good_for_.assign(bn, ok ? vp.reinit_time : 0.0);
  vio_birth_ = BinomialTable(vp.birth_fraction, vp.max_features);
  fires_.resize(static_cast<std::size_t>(N_));
  k_hi_.resize(static_cast<std::size_t>(N_));
}

namespace {
// The message of a non-finite truth entry, out of the checking loops.
[[noreturn]] __attribute__((noinline, cold)) void not_finite(const char* field, std::size_t k) {
  fail(field, "must be finite, entry " + std::to_string(k) + " is not");
}
}  // namespace

void SensorSuite::sense(const WorldView& view, const AgentOutputs& out) {
  const double dt = view.t - view.t_prev;
  if (!(dt > 0.0) || !std::isfinite(dt)) fail("t", "must be after t_prev, got dt = " + fmt(dt));
  const std::size_t bn = static_cast<std::size_t>(B_) * static_cast<std::size_t>(N_);
  for (std::size_t k = 0; k < 2 * bn; ++k)
    if (!std::isfinite(view.p[k]) || !std::isfinite(view.p_prev[k]))
      fail("p", "positions must be finite");
  // The rest of the truth as well: a NaN heading had dropped an agent's detections in
  // silence, a NaN v_send had become NaN message payloads, an inf acc_mean an inf IMU.
  const auto finite = [](const char* field, const double* x, std::size_t n) {
    for (std::size_t k = 0; k < n; ++k)
      if (!std::isfinite(x[k])) not_finite(field, k);
  };
  finite("v", view.v, 2 * bn);
  finite("heading", view.heading, bn);
  finite("heading_prev", view.heading_prev, bn);
  finite("acc_mean", view.acc_mean, 2 * bn);
  finite("v_send", view.v_send, 2 * bn);
  if (view.target_p != nullptr) finite("target_p", view.target_p, 2 * static_cast<std::size_t>(B_));
  sense_uvdar(view);
  sense_imu(view, out.imu_acc);
  sense_vio(view, out);
  sense_comm(view);
  sense_target(view, out);
}

void SensorSuite::release_rows(UvdarRows& uvdar, CommRows& comm) {
  uvdar_capacity_ = std::max(uvdar_capacity_, uvdar_.t.size());
  comm_capacity_ = std::max(comm_capacity_, comm_.t.size());
  uvdar = std::move(uvdar_);
  comm = std::move(comm_);
  uvdar_ = UvdarRows();
  comm_ = CommRows();
}

void SensorSuite::sense_uvdar(const WorldView& v) {
  // rows are written in place into buffers grown geometrically (no push_back per value),
  // after release_rows() first to the capacity the released ones had
  uvdar_.clear();
  grow_rows(uvdar_capacity_);
  std::size_t rows = 0;
  const UvdarParams& up = prm_.uvdar;
  const double dt = v.t - v.t_prev;
  const double radius = up.max_range + 2.0 * prm_.v_max * dt;
  const double r_max2 = up.max_range * up.max_range;
  const double rate = up.rate_hz;
  const double cfov = cos_fov(up);
  const UvdarThresholds th(up);
  Rng rng = r_uvdar_;  // a local copy: its state can stay in registers
  for (int w = 0; w < B_; ++w) {
    const std::size_t base = static_cast<std::size_t>(w) * static_cast<std::size_t>(N_);
    // Agent i's camera samples in (t_prev, t] are k_lo + 1 .. k_lo + n_samp, found when
    // for_each asks whether i is wanted (just before it hands over i's neighbours).
    double k_lo = 0.0;
    int n_samp = 0;
    const auto sampling = [&](int i) {
      const double ph = uvdar_phase_[base + static_cast<std::size_t>(i)];
      k_lo = std::floor((v.t_prev - ph) * rate);
      n_samp = static_cast<int>(std::floor((v.t - ph) * rate) - k_lo);
      return n_samp > 0;
    };
    // the observed agents of i: those within `radius` at t, by increasing index
    search_.for_each(
        v.p + 2 * base, N_, radius, sampling, [&](int i, const std::int32_t* js, std::size_t n_js) {
          const std::size_t a = base + static_cast<std::size_t>(i);
          const double ph = uvdar_phase_[a];
          const double ax = v.p_prev[2 * a], ay = v.p_prev[2 * a + 1];
          const double adx = v.p[2 * a] - ax, ady = v.p[2 * a + 1] - ay;
          const double psi0 = v.heading_prev[a];
          const double dpsi = wrap_pi(v.heading[a] - psi0);
          // room for every row this observer can give (n_samp x n_js), so that the row loop
          // writes through pointers taken once, without a capacity test per row
          const std::size_t most = rows + static_cast<std::size_t>(n_samp) * n_js;
          if (most > uvdar_.t.size()) grow_rows(std::max(most, 2 * rows + 64));
          std::int32_t* const row_world = uvdar_.world.data();
          std::int32_t* const row_observer = uvdar_.observer.data();
          std::int32_t* const row_observed = uvdar_.observed.data();
          double* const row_t = uvdar_.t.data();
          double* const row_z = uvdar_.z.data();
          double* const row_R = uvdar_.R.data();
          for (int slot = 0; slot < n_samp; ++slot) {
            const double s = ph + (k_lo + 1.0 + slot) / rate;
            const double f = (s - v.t_prev) / dt;
            const double psi = psi0 + f * dpsi;
            const double cpsi = std::cos(psi), spsi = std::sin(psi);
            for (std::size_t q = 0; q < n_js; ++q) {
              const std::size_t b = base + static_cast<std::size_t>(js[q]);
              const double bx = v.p_prev[2 * b], by = v.p_prev[2 * b + 1];
              const double bdx = v.p[2 * b] - bx, bdy = v.p[2 * b + 1] - by;
              const double rx = (bx - ax) + f * (bdx - adx);
              const double ry = (by - ay) + f * (bdy - ady);
              if (rx * rx + ry * ry > r_max2) continue;  // the sensor would see none beyond
              const UvdarSample m = measure_row(up, th, rng, rx, ry, psi, cpsi, spsi, cfov);
              if (!m.visible) continue;
              row_world[rows] = w;
              row_observer[rows] = i;
              row_observed[rows] = js[q];
              row_t[rows] = s;
              // element by element (not memcpy), so the sample can stay in registers
              row_z[2 * rows] = m.z[0];
              row_z[2 * rows + 1] = m.z[1];
              for (int e = 0; e < 4; ++e) row_R[4 * rows + static_cast<std::size_t>(e)] = m.R[e];
              ++rows;
            }
          }
        });
  }
  r_uvdar_ = rng;
  uvdar_.rows = rows;
}

void SensorSuite::grow_rows(std::size_t n) {
  if (n <= uvdar_.t.size()) return;
  uvdar_.world.resize(n);
  uvdar_.observer.resize(n);
  uvdar_.observed.resize(n);
  uvdar_.t.resize(n);
  uvdar_.z.resize(2 * n);
  uvdar_.R.resize(4 * n);
}

void SensorSuite::sense_imu(const WorldView& v, double* out) {
  const ImuParams& p = prm_.imu;
  const double dt = v.t - v.t_prev;
  const double n_samples = std::max(1.0, std::nearbyint(p.rate_hz * dt));
  const double walk = p.bias_random_walk * std::sqrt(dt);
  const double sigma = p.noise_density * std::sqrt(p.rate_hz) / std::sqrt(n_samples);
  Rng rng = r_imu_;  // a local copy: its state can stay in registers
  for (std::size_t k = 0; k < imu_bias_.size(); ++k) {
    imu_bias_[k] += walk * rng.normal();
    out[k] = v.acc_mean[k] + imu_bias_[k] + sigma * rng.normal();
  }
  r_imu_ = rng;
}

void SensorSuite::sense_vio(const WorldView& v, const AgentOutputs& out) {
  const VioParams& p = prm_.vio;
  const double dt = v.t - v.t_prev;
  const double p_event = 1.0 - std::exp(-p.sudden_loss_rate * dt);
  const double phi = std::exp(-dt / p.bias_tau);
  const double q = p.bias_rw * std::sqrt(p.bias_tau / 2.0 * (1.0 - phi * phi));
  const double max_f = static_cast<double>(p.max_features);
  // capacity exp(x) > max_features for x > x_full (+inf when capacity <= max_features)
  const double x_full = p.capacity > max_f ? std::log(max_f / p.capacity) + 1e-9
                                           : std::numeric_limits<double>::infinity();
  Rng rng = r_vio_;  // a local copy: its state can stay in registers
  const Threshold event(p_event);
  // logs the binomial draws would otherwise take per agent
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  const double log_keep = std::log1p(-p.sudden_loss_fraction);
  for (std::size_t a = 0; a < vio_count_.size(); ++a) {
    const double vx = v.v[2 * a], vy = v.v[2 * a + 1];
    const double speed = std::hypot(vx, vy);
    const std::int32_t c = vio_count_[a];
    double age = vio_age_sum_[a] + c * dt;
    const double hazard = speed / p.footprint + p.texture_loss_rate;
    double log_survive = -hazard * dt;
    if (p.sudden_loss_rate > 0.0 && event(rng)) log_survive += log_keep;
    const double survive = std::exp(log_survive);
    const auto alive = static_cast<std::int32_t>(
        rng.on_copy([&](Rng& r) { return r.binomial(c, survive, log_survive, kNaN); }));
    age = age * (c > 0 ? static_cast<double>(alive) / c : 0.0);
    // min(capacity exp(-speed / blur), max_features), without the exp when it is surely
    // above max_features (slow flight); the margin covers the rounding of the logs
    const double x = -speed / p.blur_speed;
    const double avail = x > x_full ? max_f : std::min(p.capacity * std::exp(x), max_f);
    const auto deficit =
        std::max<std::int64_t>(static_cast<std::int64_t>(std::floor(avail)) - alive, 0);
    const auto born =
        static_cast<std::int32_t>(rng.on_copy([&](Rng& r) { return vio_birth_(r, deficit); }));
    const std::int32_t count = std::min(alive + born, p.max_features);
    vio_count_[a] = count;
    vio_age_sum_[a] = age;
    // failure / re-initialisation
    const bool good = count >= p.min_features;
    vio_good_for_[a] = good ? vio_good_for_[a] + dt : 0.0;
    const bool ok = good && (vio_good_for_[a] >= p.reinit_time || vio_ok_[a] != 0);
    vio_ok_[a] = ok ? 1 : 0;
    // drift grows as tracking quality falls
    const double qual = std::max(static_cast<double>(count) / p.max_features, p.quality_floor);
    for (int d = 0; d < 2; ++d) {
      const std::size_t k = 2 * a + static_cast<std::size_t>(d);
      const double n_b = rng.normal() / qual, n_v = rng.normal() / qual, n_a = rng.normal() / qual;
      vio_bias_[k] = phi * vio_bias_[k] + q * n_b;
      if (ok) vio_p_[k] = vio_p_[k] + (v.p[k] - v.p_prev[k]) + vio_bias_[k] * dt;
      out.vio_p[k] = vio_p_[k];
      out.vio_v[k] = v.v[k] + vio_bias_[k] + p.vel_noise * n_v;
      out.vio_a[k] = v.acc_mean[k] + p.acc_noise * n_a;
    }
    out.vio_count[a] = count;
    out.vio_age_sum[a] = age;
    out.vio_ok[a] = ok;
  }
  r_vio_ = rng;
}

void SensorSuite::sense_comm(const WorldView& v) {
  comm_.clear();
  const CommParams& p = prm_.comm;
  if (!p.enabled) return;
  grow_comm(comm_capacity_);  // after release_rows(): the released buffers' capacity
  // Delivered: every pending message that has arrived, in the order sent. The messages of
  // earlier periods come first in that order, so they are delivered (or kept) first and
  // this period's go straight to the rows when they arrive within it (latency < the rest
  // of the period), else to the queue after the kept ones: the order of a single queue.
  const double t_due = v.t + 1e-12;
  std::size_t rows = 0;
  const auto deliver = [&](std::int32_t w, std::int32_t receiver, std::int32_t sender,
                           double t_stamp, double vx, double vy) {
    if (rows == comm_.t.size()) grow_comm(2 * rows + 64);
    comm_.world[rows] = w;
    comm_.receiver[rows] = receiver;
    comm_.sender[rows] = sender;
    comm_.t[rows] = t_stamp;
    comm_.v[2 * rows] = vx;
    comm_.v[2 * rows + 1] = vy;
    ++rows;
  };
  std::size_t keep = 0;
  for (const Pending& m : pending_) {
    if (m.arrival <= t_due)
      deliver(m.world, m.receiver, m.sender, m.t, m.vx, m.vy);
    else
      pending_[keep++] = m;
  }
  pending_.resize(keep);
  const double rate = p.rate_hz;
  const Threshold lost(p.p_loss);
  Rng rng = r_comm_;  // a local copy: its state can stay in registers
  // one sender's messages to the receivers `js` (ascending), each lost independently. The
  // payload is the sender's estimate at t_prev (its stack's last output), and so is the stamp:
  // the message leaves at the send instant and arrives `latency` later.
  const double t_stamp = v.t_prev;
  const auto send = [&](int w, std::size_t a, int i, const std::int32_t* js, std::size_t n_js) {
    const double t_send = comm_phase_[a] + k_hi_[static_cast<std::size_t>(i)] / rate;
    const double arrival = t_send + p.latency;
    const double vx = v.v_send[2 * a], vy = v.v_send[2 * a + 1];
    const bool due = arrival <= t_due;
    for (std::size_t q = 0; q < n_js; ++q) {
      if (lost(rng)) continue;
      if (due)
        deliver(w, js[q], i, t_stamp, vx, vy);
      else
        pending_.push_back(Pending{arrival, w, js[q], i, t_stamp, vx, vy});
    }
  };
  for (int w = 0; w < B_; ++w) {
    const std::size_t base = static_cast<std::size_t>(w) * static_cast<std::size_t>(N_);
    bool any = false;
    for (int i = 0; i < N_; ++i) {
      const double ph = comm_phase_[base + static_cast<std::size_t>(i)];
      const double k_hi = std::floor((v.t - ph) * rate);
      const double k_lo = std::floor((v.t_prev - ph) * rate);
      k_hi_[static_cast<std::size_t>(i)] = k_hi;
      fires_[static_cast<std::size_t>(i)] = k_hi > k_lo ? 1 : 0;  // send the latest instant
      any = any || k_hi > k_lo;
    }
    if (!any) continue;
    search_.for_each(
        v.p + 2 * base, N_, p.max_range,
        [&](int i) { return fires_[static_cast<std::size_t>(i)] != 0; },
        [&](int i, const std::int32_t* js, std::size_t n_js) {
          send(w, base + static_cast<std::size_t>(i), i, js, n_js);
        });
  }
  r_comm_ = rng;
  comm_.rows = rows;
}

void SensorSuite::grow_comm(std::size_t n) {
  if (n <= comm_.t.size()) return;
  comm_.world.resize(n);
  comm_.receiver.resize(n);
  comm_.sender.resize(n);
  comm_.t.resize(n);
  comm_.v.resize(2 * n);
}

void SensorSuite::sense_target(const WorldView& v, const AgentOutputs& out) {
  const TargetSensorParams& p = prm_.target;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Threshold missed(p.p_miss);
  for (int w = 0; w < B_; ++w)
    for (int i = 0; i < N_; ++i) {
      const std::size_t a =
          static_cast<std::size_t>(w) * static_cast<std::size_t>(N_) + static_cast<std::size_t>(i);
      double* z = out.target_z + 2 * a;
      double* R = out.target_R + 4 * a;
      bool seen = false;
      double var = 1.0;
      if (v.target_p != nullptr) {
        const double rx = v.target_p[2 * w] - v.p[2 * a];
        const double ry = v.target_p[2 * w + 1] - v.p[2 * a + 1];
        const double d = std::hypot(rx, ry);
        if (std::isfinite(d) && d <= p.max_range && !missed(r_target_)) {
          const double sigma = p.sigma0 + p.sigma_rel * d;
          seen = true;
          var = sigma * sigma;
          z[0] = rx + r_target_.normal() * sigma;
          z[1] = ry + r_target_.normal() * sigma;
        }
      }
      if (!seen) z[0] = z[1] = nan;
      R[0] = R[3] = var;
      R[1] = R[2] = 0.0;
      out.target_seen[a] = seen;
    }
}

}  // namespace swarmfly
