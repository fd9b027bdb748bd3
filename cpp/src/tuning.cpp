// The Ceres problem of the Q/R tuner (see tuning.hpp and docs/model/tuning.md).
#include "swarmfly/tuning.hpp"

#include <ceres/ceres.h>

#include <algorithm>
#include <array>
#include <limits>
#include <memory>

#include "swarmfly/check.hpp"

namespace swarmfly {

namespace {

constexpr int kNumParams = 12;  // log q (6), log r (3 kinds x 2 axes)
constexpr double kTiny = 1e-300;

// ---- special functions ------------------------------------------------------------

double digamma(double x) {
  double r = 0.0;
  while (x < 12.0) {
    r -= 1.0 / x;
    x += 1.0;
  }
  const double f = 1.0 / (x * x);
  return r + std::log(x) - 0.5 / x -
         f * (1.0 / 12 - f * (1.0 / 120 - f * (1.0 / 252 - f * (1.0 / 240 - f / 132))));
}

double trigamma(double x) {
  double r = 0.0;
  while (x < 12.0) {
    r += 1.0 / (x * x);
    x += 1.0;
  }
  const double f = 1.0 / (x * x);
  return r + 1.0 / x + f / 2 +
         f / x * (1.0 / 6 - f * (1.0 / 30 - f * (1.0 / 42 - f * (1.0 / 30 - f * 5.0 / 66))));
}

// Regularized lower incomplete gamma P(a, x) (series / continued fraction).
double gamma_p(double a, double x) {
  if (x <= 0.0) return 0.0;
  const double lg = std::lgamma(a);
  if (x < a + 1.0) {
    double ap = a, sum = 1.0 / a, del = sum;
    for (int n = 0; n < 100000; ++n) {
      ap += 1.0;
      del *= x / ap;
      sum += del;
      if (std::abs(del) < std::abs(sum) * 1e-16) break;
    }
    return sum * std::exp(-x + a * std::log(x) - lg);
  }
  const double fpmin = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / fpmin, d = 1.0 / b, h = d;
  for (int i = 1; i < 100000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < fpmin) d = fpmin;
    c = b + an / c;
    if (std::abs(c) < fpmin) c = fpmin;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < 1e-16) break;
  }
  return 1.0 - std::exp(-x + a * std::log(x) - lg) * h;
}

const char* termination_name(ceres::TerminationType t) {
  switch (t) {
    case ceres::CONVERGENCE:
      return "CONVERGENCE";
    case ceres::NO_CONVERGENCE:
      return "NO_CONVERGENCE";
    case ceres::FAILURE:
      return "FAILURE";
    case ceres::USER_SUCCESS:
      return "USER_SUCCESS";
    case ceres::USER_FAILURE:
      return "USER_FAILURE";
  }
  return "UNKNOWN";
}

std::array<double, kNumParams> to_theta(const NoiseParams& p) {
  std::array<double, kNumParams> th{};
  for (int i = 0; i < 6; ++i) th[i] = std::log(p.process_noise(i));
  for (int k = 0; k < 3; ++k)
    for (int a = 0; a < 2; ++a) th[6 + 2 * k + a] = std::log(p.measurement_noise(k, a));
  return th;
}

NoiseParams from_theta(const std::array<double, kNumParams>& th, const Vec6& init_cov) {
  NoiseParams p;
  for (int i = 0; i < 6; ++i) p.process_noise(i) = std::exp(th[i]);
  for (int k = 0; k < 3; ++k)
    for (int a = 0; a < 2; ++a) p.measurement_noise(k, a) = std::exp(th[6 + 2 * k + a]);
  p.initial_covariance = init_cov;
  return p;
}

// ---- the residuals of one Monte Carlo run ---------------------------------------------

struct ObjectiveShape {
  TuningMode mode;
  RModel r_model;
  std::size_t burn_in;
  int window;
  int lags;
  double w_nees, w_nis, w_white;
  bool deviance;          // deviance residuals (else log-ratio residuals)
  double c_nees, s_nees;  // log-ratio: E and sd of log chi2(3); deviance: 3 and rms
  double c_nis, s_nis;    // the same for chi2(window)
  double gate;            // NIS threshold, <= 0: none
  double timeout;         // re-creation after this many seconds without a position
};

// The parameter block holds only the free log-variances (padded to N); the fixed ones are
// constants of the functor. A Jet as wide as the free parameters, not as all twelve, is
// what keeps the cost cheap (the Jacobian pass dominates the solve).
struct FreeMap {
  std::array<double, kNumParams> theta;  ///< all log-parameters (fixed ones used as is)
  std::vector<int> free;                 ///< indices into theta of the block's entries
};

// Residual of one chi-square(d) statistic X (standardized by s, centred by c, see
// ObjectiveShape). Deviance: sign(y - 1) sqrt(2 (y - log y - 1)), y = X / d, whose squares
// are minimized where the *arithmetic* mean of X is d (the gamma deviance; the average
// NEES criterion); near y = 1 its series avoids the cancellation. Log-ratio: log X - c,
// whose squares are minimized where E[log X] = E[log chi2(d)].
template <typename T>
T chi2_residual(const T& X, bool deviance, double c, double s) {
  using std::log;
  using std::sqrt;
  if (!deviance) return (log(X + T(kTiny)) - T(c)) / T(s);
  const T t = X / T(c) - T(1.0);
  if (ceres::abs(t) < T(1e-2)) {
    const T g = T(1.0) - T(2.0 / 3.0) * t + T(0.5) * t * t - T(0.4) * t * t * t;
    return t * sqrt(g) / T(s);
  }
  const T y = X / T(c) + T(kTiny);
  const T f = T(2.0) * (y - log(y) - T(1.0));
  return (t > T(0.0) ? sqrt(f) : -sqrt(f)) / T(s);
}

template <typename Model, int N>
class RunCost {
 public:
  RunCost(const Model& model, const TuningData& d, std::size_t run, const Vec6& init_cov,
          const ObjectiveShape& s, const FreeMap& map)
      : model_(model), d_(d), run_(run), init_cov_(init_cov), s_(s), map_(map) {
    // Count the residuals from the data alone (they do not depend on the parameters).
    std::array<std::array<int, 2>, 3> updates{};
    const std::size_t b = d.run_offsets[run], e = d.run_offsets[run + 1];
    for (std::size_t i = b; i < e; ++i) {
      if (i - b < s.burn_in) continue;
      if (s.mode == TuningMode::Nees) n_nees_ += 2;
      const int k = d.kind[i];
      if (k >= 0 && !(i == b && d.x0.empty()))
        for (int a = 0; a < 2; ++a) ++updates[k][a];
    }
    for (int k = 0; k < 3; ++k)
      for (int a = 0; a < 2; ++a) {
        const int m = updates[k][a];
        n_win_ += m / s.window;
        if (s.lags > 0 && m >= 4 * s.lags) n_white_ += s.lags;
        stream_len_[k][a] = m;
      }
    total_ = n_nees_ + n_win_ + n_white_;
    norm_ = total_ > 0 ? 1.0 / std::sqrt(static_cast<double>(total_)) : 0.0;
  }

  int num_residuals() const { return total_; }
  int nees_terms() const { return n_nees_; }
  int nis_terms() const { return n_win_; }
  /// Updates of the longest (kind, axis) stream after the burn-in.
  int longest_stream() const {
    int m = 0;
    for (const auto& k : stream_len_) m = std::max({m, k[0], k[1]});
    return m;
  }

  template <typename T>
  bool operator()(const T* block, T* res) const {
    using std::log;
    using std::sqrt;
    std::array<T, kNumParams> th;
    for (int i = 0; i < kNumParams; ++i) th[i] = T(map_.theta[i]);
    for (std::size_t j = 0; j < map_.free.size(); ++j) th[map_.free[j]] = block[j];
    const T* theta = th.data();
    std::array<std::array<std::vector<T>, 2>, 3> u;    // normalized innovations per stream
    std::array<std::array<std::vector<T>, 2>, 3> nis;  // per-axis NIS per stream
    for (int k = 0; k < 3; ++k)
      for (int a = 0; a < 2; ++a) {
        u[k][a].reserve(stream_len_[k][a]);
        nis[k][a].reserve(stream_len_[k][a]);
      }
    int j = 0;
    const double* truth = d_.truth.data();
    tuning_detail::run_filter<T>(
        model_, d_, run_, theta, init_cov_, s_.r_model,
        [&](const tuning_detail::StepView<T>& v) {
          if (v.k < s_.burn_in) return;
          if (s_.mode == TuningMode::Nees)
            for (int a = 0; a < 2; ++a) {
              const T x = tuning_detail::axis_nees(v.x, v.P, truth + 6 * v.row, a);
              res[j++] = T(s_.w_nees * norm_) * chi2_residual(x, s_.deviance, s_.c_nees, s_.s_nees);
            }
          if (v.kind != TuningKind::None && !(v.created && v.k == 0)) {
            const int k = static_cast<int>(v.kind);
            for (int a = 0; a < 2; ++a) {
              if (v.gated || v.created) {  // its expectation: E[u] = 0, E[u^2] = 1
                u[k][a].push_back(T(0.0));
                nis[k][a].push_back(T(1.0));
                continue;
              }
              const T un = v.inn->nu(a) / sqrt(v.inn->S(a, a));
              u[k][a].push_back(un);
              nis[k][a].push_back(un * un);
            }
          }
        },
        s_.gate, s_.timeout);
    for (int k = 0; k < 3; ++k)
      for (int a = 0; a < 2; ++a) {
        const auto& xs = nis[k][a];
        const int m = static_cast<int>(xs.size());
        for (int w = 0; w + s_.window <= m; w += s_.window) {
          T sum(0.0);
          for (int i = 0; i < s_.window; ++i) sum += xs[w + i];
          res[j++] = T(s_.w_nis * norm_) * chi2_residual(sum, s_.deviance, s_.c_nis, s_.s_nis);
        }
        if (s_.lags > 0 && m >= 4 * s_.lags) {
          const auto& us = u[k][a];
          T den(0.0);
          for (int i = 0; i < m; ++i) den += us[i] * us[i];
          for (int l = 1; l <= s_.lags; ++l) {
            T num(0.0);
            for (int i = l; i < m; ++i) num += us[i] * us[i - l];
            // sqrt(m) * autocorrelation: unit variance for a white sequence.
            res[j++] = T(s_.w_white * std::sqrt(static_cast<double>(m)) * norm_) * num / den;
          }
        }
      }
    if (j != total_) return false;  // cannot happen: the counts are fixed by the data
    for (int i = 0; i < total_; ++i)
      if (!ceres::isfinite(res[i])) return false;
    return true;
  }

 private:
  const Model& model_;
  const TuningData& d_;
  std::size_t run_;
  Vec6 init_cov_;
  ObjectiveShape s_;
  const FreeMap& map_;
  int n_nees_ = 0, n_win_ = 0, n_white_ = 0, total_ = 0;
  double norm_ = 0.0;
  std::array<std::array<int, 2>, 3> stream_len_{};
};

ceres::LossFunction* make_loss(const std::string& name, double a) {
  if (name == "none") return nullptr;
  if (name == "huber") return new ceres::HuberLoss(a);
  if (name == "cauchy") return new ceres::CauchyLoss(a);
  if (name == "soft_l1") return new ceres::SoftLOneLoss(a);
  fail("loss", "must be none, huber, cauchy or soft_l1, got '" + name + "'");
}

double gate_threshold(double probability) {
  return probability > 0.0 ? chi2_2dof_quantile(probability) : 0.0;
}

template <typename Model>
ConsistencyStats evaluate_impl(const Model& model, const TuningData& d, const NoiseParams& p,
                               RModel r_model, int burn_in, double probability,
                               double gate_probability, double timeout) {
  const double gate = gate_threshold(gate_probability);
  const auto th = to_theta(p);
  std::size_t steps = 0;
  for (std::size_t r = 0; r < d.runs(); ++r)
    steps = std::max(steps, d.run_offsets[r + 1] - d.run_offsets[r]);
  std::vector<double> nees_sum(steps, 0.0), nis_sum(steps, 0.0);
  ConsistencyStats s;
  s.nees_count.assign(steps, 0);
  s.nis_count.assign(steps, 0);
  const bool truth = d.has_truth();
  double nees_all = 0.0, nis_all = 0.0;
  long n_nees_all = 0, n_nis_all = 0;
  for (std::size_t r = 0; r < d.runs(); ++r) {
    tuning_detail::run_filter<double>(
        model, d, r, th.data(), p.initial_covariance, r_model,
        [&](const tuning_detail::StepView<double>& v) {
          if (truth) {
            Vec6 e;
            for (int i = 0; i < 6; ++i) e(i) = v.x(i) - d.truth[6 * v.row + i];
            const double x = tuning_detail::quad_inv<double, 6>(v.P, e);
            nees_sum[v.k] += x;
            ++s.nees_count[v.k];
            if (v.k >= static_cast<std::size_t>(burn_in)) {
              nees_all += x;
              ++n_nees_all;
            }
          }
          if (v.inn != nullptr && v.gated) ++s.gated;
          if (v.created && v.k > 0) ++s.recreated;
          if (v.inn != nullptr && !v.gated) {
            nis_sum[v.k] += v.inn->nis;
            ++s.nis_count[v.k];
            if (v.k >= static_cast<std::size_t>(burn_in)) {
              nis_all += v.inn->nis;
              ++n_nis_all;
            }
          }
        },
        gate, timeout);
  }
  const double plo = 0.5 * (1.0 - probability), phi = 0.5 * (1.0 + probability);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  s.nees.assign(steps, nan);
  s.nees_lo.assign(steps, nan);
  s.nees_hi.assign(steps, nan);
  s.nis.assign(steps, nan);
  s.nis_lo.assign(steps, nan);
  s.nis_hi.assign(steps, nan);
  int in_nees = 0, n_nees = 0, in_nis = 0, n_nis = 0;
  // Step k's mean of `count` statistics of `dof` degrees of freedom each, its two-sided
  // interval, and whether it lies inside (counted after the burn-in).
  auto bin = [&](std::size_t k, double count, double sum, double dof, std::vector<double>& mean,
                 std::vector<double>& lo, std::vector<double>& hi, int& inside, int& total) {
    if (count <= 0) return;
    mean[k] = sum / count;
    lo[k] = chi2_quantile(plo, dof * count) / count;
    hi[k] = chi2_quantile(phi, dof * count) / count;
    if (k >= static_cast<std::size_t>(burn_in)) {
      ++total;
      inside += mean[k] >= lo[k] && mean[k] <= hi[k];
    }
  };
  for (std::size_t k = 0; k < steps; ++k) {
    bin(k, s.nees_count[k], nees_sum[k], 6.0, s.nees, s.nees_lo, s.nees_hi, in_nees, n_nees);
    bin(k, s.nis_count[k], nis_sum[k], 2.0, s.nis, s.nis_lo, s.nis_hi, in_nis, n_nis);
  }
  if (n_nees > 0) s.nees_fraction_inside = static_cast<double>(in_nees) / n_nees;
  if (n_nis > 0) s.nis_fraction_inside = static_cast<double>(in_nis) / n_nis;
  if (n_nees_all > 0) s.nees_mean = nees_all / static_cast<double>(n_nees_all);
  if (n_nis_all > 0) s.nis_mean = nis_all / static_cast<double>(n_nis_all);
  return s;
}

template <typename Model, int N>
void solve(const Model& model, const TuningData& d, const NoiseParams& initial,
           const TuningOptions& o, const ObjectiveShape& s, FreeMap& map,
           ceres::Solver::Summary& sum) {
  const int nfree = static_cast<int>(map.free.size());
  std::array<double, N> block{};
  for (int j = 0; j < nfree; ++j) block[j] = map.theta[map.free[j]];
  ceres::Problem problem;
  int nees_terms = 0, nis_terms = 0, longest = 0;
  for (std::size_t r = 0; r < d.runs(); ++r) {
    auto* f = new RunCost<Model, N>(model, d, r, initial.initial_covariance, s, map);
    const int m = f->num_residuals();
    nees_terms += f->nees_terms();
    nis_terms += f->nis_terms();
    longest = std::max(longest, f->longest_stream());
    if (m == 0) {
      delete f;
      continue;
    }
    auto* cost = new ceres::AutoDiffCostFunction<RunCost<Model, N>, ceres::DYNAMIC, N>(f, m);
    problem.AddResidualBlock(cost, make_loss(o.loss, o.loss_scale), block.data());
  }
  // With neither NEES terms nor updates after the burn-in there is nothing to match.
  if (nees_terms == 0 && longest == 0)
    fail("burn_in", "no run has a step after the burn-in of " + std::to_string(o.burn_in) +
                        " rows: nothing to match");
  const std::string after = " updates after the burn-in of " + std::to_string(o.burn_in) +
                            " rows (the longest stream, one measurement kind and axis of a "
                            "run, has " +
                            std::to_string(longest) + ")";
  // NIS terms asked for (nis_weight > 0) that the data cannot give are an error naming
  // nis_window: they had been dropped silently (NIS mode then fell back on the whiteness
  // terms alone), or blamed on the burn-in when they were the only group. The whiteness terms
  // come from the streams with at least 4 lags' updates, documented, and may be none. Past
  // these two checks some residual exists: NIS mode needs nis_weight > 0, so it has NIS
  // terms, and NEES mode has a NEES term for every row after the burn-in.
  if (s.w_nis > 0.0 && nis_terms == 0)
    fail("nis_window", "no stream has nis_window = " + std::to_string(o.nis_window) + after +
                           ": no NIS term; shorten nis_window" +
                           (s.mode == TuningMode::Nees ? " or set nis_weight = 0" : ""));
  if (nfree < N) {  // padding entries of the block
    std::vector<int> pad;
    for (int j = nfree; j < N; ++j) pad.push_back(j);
    problem.SetManifold(block.data(), new ceres::SubsetManifold(N, pad));
  }
  for (int j = 0; j < nfree; ++j) {
    problem.SetParameterLowerBound(block.data(), j, o.log_lower);
    problem.SetParameterUpperBound(block.data(), j, o.log_upper);
  }
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = o.function_tolerance;
  so.gradient_tolerance = o.gradient_tolerance;
  so.parameter_tolerance = o.parameter_tolerance;
  so.num_threads = o.num_threads;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solve(so, &problem, &sum);
  for (int j = 0; j < nfree; ++j) map.theta[map.free[j]] = block[j];
}

template <typename Model>
TuningResult tune_impl(const Model& model, const TuningData& d, const NoiseParams& initial,
                       const TuningOptions& o) {
  o.validate();
  initial.validate();
  d.validate(o.mode == TuningMode::Nees, Model::has_input);
  for (std::size_t i = 0; i < d.rows(); ++i)
    if (!Model::allows(static_cast<TuningKind>(d.kind[i])))
      fail("kind", "row " + std::to_string(i) + " has kind " + std::to_string(d.kind[i]) +
                       ", which this filter model does not measure");

  const bool dev = o.statistic == "deviance";
  // Standardization: log-ratio residuals by sd[log chi2(d)]; deviance residuals by their
  // rms under chi2(d), E[2 (X/d - log(X/d) - 1)] = 2 (log d - E[log chi2(d)]).
  auto centre = [&](double dof) { return dev ? dof : log_chi2_mean(dof); };
  auto spread = [&](double dof) {
    return dev ? std::sqrt(2.0 * (std::log(dof) - log_chi2_mean(dof)))
               : std::sqrt(log_chi2_var(dof));
  };
  ObjectiveShape s{o.mode,
                   o.r_model,
                   static_cast<std::size_t>(o.burn_in),
                   o.nis_window,
                   o.whiteness_lags,
                   o.nees_weight,
                   o.nis_weight,
                   o.whiteness_weight,
                   dev,
                   centre(3.0),
                   spread(3.0),
                   centre(o.nis_window),
                   spread(o.nis_window),
                   gate_threshold(o.gate_probability),
                   o.timeout};

  // Which parameters the data can inform: Q always, r of a kind only if it is measured.
  bool kind_seen[3] = {false, false, false};
  for (std::size_t i = 0; i < d.rows(); ++i)
    if (d.kind[i] >= 0) kind_seen[d.kind[i]] = true;
  std::vector<int> constant;
  for (int i = 0; i < 6; ++i)
    if (!o.tune_q[i]) constant.push_back(i);
  for (int k = 0; k < 3; ++k)
    for (int a = 0; a < 2; ++a)
      if (!o.tune_r[k][a] || !kind_seen[k]) constant.push_back(6 + 2 * k + a);

  TuningResult res;
  res.initial = initial;
  res.before = evaluate_impl(model, d, initial, o.r_model, o.burn_in, o.probability,
                             o.gate_probability, o.timeout);
  if (static_cast<int>(constant.size()) == kNumParams)
    fail("tune_q/tune_r", "every parameter is held fixed: nothing to tune");

  FreeMap map;
  map.theta = to_theta(initial);
  for (int i = 0; i < kNumParams; ++i)
    map.theta[i] = std::clamp(map.theta[i], o.log_lower, o.log_upper);
  for (int i = 0; i < kNumParams; ++i)
    if (std::find(constant.begin(), constant.end(), i) == constant.end()) map.free.push_back(i);
  const int nfree = static_cast<int>(map.free.size());
  ceres::Solver::Summary sum;
  if (nfree <= 4)
    solve<Model, 4>(model, d, initial, o, s, map, sum);
  else if (nfree <= 8)
    solve<Model, 8>(model, d, initial, o, s, map, sum);
  else
    solve<Model, kNumParams>(model, d, initial, o, s, map, sum);
  const auto& theta = map.theta;

  res.tuned = from_theta(theta, initial.initial_covariance);
  // Parameters held fixed keep their exact initial value (no log/exp round trip).
  for (int i : constant) {
    if (i < 6)
      res.tuned.process_noise(i) = initial.process_noise(i);
    else
      res.tuned.measurement_noise((i - 6) / 2, (i - 6) % 2) =
          initial.measurement_noise((i - 6) / 2, (i - 6) % 2);
  }
  res.after = evaluate_impl(model, d, res.tuned, o.r_model, o.burn_in, o.probability,
                            o.gate_probability, o.timeout);
  res.converged = sum.termination_type == ceres::CONVERGENCE;
  res.usable = sum.IsSolutionUsable();
  res.termination = termination_name(sum.termination_type);
  res.message = sum.message;
  res.initial_cost = sum.initial_cost;
  res.final_cost = sum.final_cost;
  res.iterations = static_cast<int>(sum.iterations.size()) - 1;
  res.successful_steps = sum.num_successful_steps;
  res.unsuccessful_steps = sum.num_unsuccessful_steps;
  res.num_residuals = sum.num_residuals;
  res.num_parameters = sum.num_effective_parameters;
  res.num_threads_used = sum.num_threads_used;
  res.time_s = sum.total_time_in_seconds;
  res.brief_report = sum.BriefReport();
  return res;
}

}  // namespace

// ---- public functions -----------------------------------------------------------------

double log_chi2_mean(double dof) {
  check_positive("dof", dof);
  return digamma(0.5 * dof) + std::log(2.0);
}

double log_chi2_var(double dof) {
  check_positive("dof", dof);
  return trigamma(0.5 * dof);
}

/// Degrees of freedom beyond which chi2_quantile uses the Wilson-Hilferty approximation.
constexpr double kChi2WilsonHilfertyDof = 1e7;

double chi2_quantile(double p, double dof) {
  check_positive("dof", dof);
  if (!(p > 0.0 && p < 1.0)) fail("p", "must lie in (0, 1), got " + fmt(p));
  if (dof > kChi2WilsonHilfertyDof) {
    // The series and the continued fraction of gamma_p need O(sqrt(dof)) terms and lose the
    // exponent to cancellation beyond ~1e8 degrees of freedom (chi2_interval(0.95, 6,
    // 2**31 - 1) had been 0.6 % off in its lower half-width): Wilson-Hilferty's cube of a
    // normal, whose error falls as 1 / dof, far below the bisection's 1e-14 here. The normal
    // quantile by bisection on erfc.
    double zlo = -40.0, zhi = 40.0;
    for (int i = 0; i < 200 && zhi - zlo > 1e-15; ++i) {
      const double mid = 0.5 * (zlo + zhi);
      (0.5 * std::erfc(-mid / std::sqrt(2.0)) < p ? zlo : zhi) = mid;
    }
    const double z = 0.5 * (zlo + zhi), c = 2.0 / (9.0 * dof);
    const double r = 1.0 - c + z * std::sqrt(c);
    return dof * r * r * r;
  }
  const double a = 0.5 * dof;
  double lo = 0.0, hi = std::max(1.0, dof);
  while (gamma_p(a, 0.5 * hi) < p) hi *= 2.0;
  for (int i = 0; i < 200 && hi - lo > 1e-14 * hi; ++i) {
    const double mid = 0.5 * (lo + hi);
    (gamma_p(a, 0.5 * mid) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

void TuningData::validate(bool needs_truth, bool needs_input) const {
  const std::size_t n = rows();
  if (run_offsets.size() < 2) fail("logs", "no runs: at least one run is needed");
  if (run_offsets.front() != 0 || run_offsets.back() != n)
    fail("run_offsets", "must start at 0 and end at the number of rows " + std::to_string(n));
  for (std::size_t r = 0; r + 1 < run_offsets.size(); ++r)
    if (run_offsets[r + 1] <= run_offsets[r])
      fail("logs", "run " + std::to_string(r) + " has no rows");
  if (kind.size() != n || z.size() != 2 * n || R.size() != 4 * n)
    fail("logs", "t, kind, z and R must have n, n, 2n and 4n entries (mismatched lengths)");
  if (needs_truth && truth.empty())
    fail("truth", "is required in NEES mode (use the NIS mode for data without ground truth)");
  if (!truth.empty() && truth.size() != 6 * n)
    fail("truth", "must have 6 entries per row (" + std::to_string(6 * n) + "), got " +
                      std::to_string(truth.size()) + " (mismatched lengths)");
  if (!u.empty() && u.size() != 2 * n)
    fail("u", "must have 2 entries per row (mismatched lengths)");
  if (needs_input && u.empty()) fail("u", "the focal model needs its input v_d on every row");
  if (!x0.empty() && x0.size() != 6 * runs()) fail("x0", "must have 6 entries per run");
  for (double v : x0) check_finite("x0", v);
  for (double v : u) check_finite("u", v);
  // Within 1e150 as the Python side bounds them: 1e300 had given an inf NEES / NIS.
  for (double v : truth) check_magnitude("truth", v);
  for (std::size_t r = 0; r < runs(); ++r) {
    const std::size_t b = run_offsets[r];
    if (x0.empty() && kind[b] != static_cast<std::int8_t>(TuningKind::Position))
      fail("kind", "run " + std::to_string(r) +
                       " starts without a position measurement and no x0 is given: the track "
                       "cannot be created");
    for (std::size_t i = b; i < run_offsets[r + 1]; ++i) {
      check_time_stamp("t", t[i]);
      if (i > b && t[i] < t[i - 1])
        fail("t", "must be non-decreasing inside a run; run " + std::to_string(r) + " row " +
                      std::to_string(i) + " goes back from " + fmt(t[i - 1]) + " to " + fmt(t[i]));
      if (kind[i] < -1 || kind[i] > 2)
        fail("kind", "row " + std::to_string(i) + " has kind " + std::to_string(kind[i]) +
                         "; must be -1 (none), 0 (position), 1 (velocity) or 2 (acceleration)");
      if (kind[i] < 0) continue;
      if (!within_magnitude(z[2 * i]) || !within_magnitude(z[2 * i + 1]))
        fail("z", "row " + std::to_string(i) +
                      " is a measurement: z must be finite and at most 1e150 in magnitude");
      check_covariance2("R",
                        Eigen::Map<const Eigen::Matrix<double, 2, 2, Eigen::RowMajor>>(&R[4 * i]));
    }
  }
}

namespace {

// The probability of a two-sided chi-square interval: its upper end (1 + p) / 2 must stay
// below 1 in double, else the quantile is infinite. 1 - 1e-16 had passed "(0, 1)" and then
// failed inside chi2_quantile as "p: must lie in (0, 1), got 1" (the rounded (1 + p) / 2).
void check_interval_probability(double probability) {
  if (!(probability > 0.0 && probability <= 1.0 - 1e-15))
    fail("probability", "must lie in (0, 1), at most 1 - 1e-15, got " + fmt(probability));
}

}  // namespace

void NoiseParams::validate() const {
  // The filters' bound (check.hpp): beyond it the runs' innovations overflow.
  check_variances("process_noise", process_noise, true);
  check_variances("measurement_noise", measurement_noise, true);
  check_variances("initial_covariance", initial_covariance, true);
}

void TuningOptions::validate() const {
  if (burn_in < 0) fail("burn_in", "must be >= 0, got " + std::to_string(burn_in));
  if (nis_window < 1) fail("nis_window", "must be >= 1, got " + std::to_string(nis_window));
  if (whiteness_lags < 0)
    fail("whiteness_lags", "must be >= 0, got " + std::to_string(whiteness_lags));
  check_nonnegative("nees_weight", nees_weight);
  check_nonnegative("nis_weight", nis_weight);
  check_nonnegative("whiteness_weight", whiteness_weight);
  // The whiteness terms do not depend on the scale of Q and R: alone they had let R collapse
  // (to 1e-8 of the truth, held-out NEES 3e8), reported as converged.
  if (mode == TuningMode::Nis && !(nis_weight > 0.0))
    fail("nis_weight",
         "NIS mode needs nis_weight > 0 (the whiteness terms alone leave the scale of Q and R "
         "free), got " +
             fmt(nis_weight));
  if (mode == TuningMode::Nees && !(nees_weight > 0.0 || nis_weight > 0.0))
    fail("nees_weight", "NEES mode needs nees_weight or nis_weight > 0");
  check_positive("loss_scale", loss_scale);
  if (loss != "none" && loss != "huber" && loss != "cauchy" && loss != "soft_l1")
    fail("loss", "must be none, huber, cauchy or soft_l1, got '" + loss + "'");
  check_finite("log_lower", log_lower);
  check_finite("log_upper", log_upper);
  if (!(log_lower < log_upper)) fail("log_lower", "must be < log_upper");
  // A tuned variance exp(log_upper) is a filter's: at most kMaxVariance.
  check_at_most("log_upper", log_upper, std::log(kMaxVariance), "log(1e30) = 69.08",
                "a tuned variance is at most the filters' 1e30");
  if (max_iterations < 0)
    fail("max_iterations", "must be >= 0, got " + std::to_string(max_iterations));
  check_nonnegative("function_tolerance", function_tolerance);
  check_nonnegative("gradient_tolerance", gradient_tolerance);
  check_nonnegative("parameter_tolerance", parameter_tolerance);
  if (num_threads < 1) fail("num_threads", "must be >= 1, got " + std::to_string(num_threads));
  check_interval_probability(probability);
  if (!(gate_probability >= 0.0 && gate_probability < 1.0))
    fail("gate_probability", "must lie in [0, 1) (0: no gate), got " + fmt(gate_probability));
  if (!(timeout > 0.0)) fail("timeout", "must be > 0 (infinity: never), got " + fmt(timeout));
  if (statistic != "deviance" && statistic != "log_ratio")
    fail("statistic", "must be deviance or log_ratio, got '" + statistic + "'");
}

namespace {

// The checks both evaluate_* entry points share, then the run of the model.
template <typename Model>
ConsistencyStats evaluate_checked(const Model& model, const char* model_name, const char* lacks,
                                  const TuningData& d, const NoiseParams& p, RModel r_model,
                                  int burn_in, double probability, double gate_probability,
                                  double timeout) {
  p.validate();
  d.validate(false, Model::has_input);
  if (burn_in < 0) fail("burn_in", "must be >= 0");
  check_interval_probability(probability);
  if (!(gate_probability >= 0.0 && gate_probability < 1.0))
    fail("gate_probability", "must lie in [0, 1) (0: no gate)");
  if (!(timeout > 0.0)) fail("timeout", "must be > 0");
  for (std::size_t i = 0; i < d.rows(); ++i)
    if (!Model::allows(static_cast<TuningKind>(d.kind[i])))
      fail("kind",
           "row " + std::to_string(i) + ": the " + model_name + " model has no " + lacks + " rows");
  return evaluate_impl(model, d, p, r_model, burn_in, probability, gate_probability, timeout);
}

}  // namespace

ConsistencyStats evaluate_neighbour(const TuningData& d, const NoiseParams& p, RModel r_model,
                                    int burn_in, double probability, double gate_probability,
                                    double timeout) {
  return evaluate_checked(NeighbourModel{}, "neighbour", "acceleration", d, p, r_model, burn_in,
                          probability, gate_probability, timeout);
}

ConsistencyStats evaluate_focal(const TuningData& d, const NoiseParams& p, double tau,
                                RModel r_model, int burn_in, double probability,
                                double gate_probability, double timeout,
                                bool velocity_from_acceleration) {
  check_positive("tau", tau);
  FocalModel m;
  m.tau = tau;
  m.velocity_from_acceleration = velocity_from_acceleration;
  return evaluate_checked(m, "focal", "velocity", d, p, r_model, burn_in, probability,
                          gate_probability, timeout);
}

TuningResult tune_neighbour(const TuningData& d, const NoiseParams& initial,
                            const TuningOptions& options) {
  return tune_impl(NeighbourModel{}, d, initial, options);
}

TuningResult tune_focal(const TuningData& d, const NoiseParams& initial, double tau,
                        const TuningOptions& options, bool velocity_from_acceleration) {
  check_positive("tau", tau);
  FocalModel m;
  m.tau = tau;
  m.velocity_from_acceleration = velocity_from_acceleration;
  return tune_impl(m, d, initial, options);
}

}  // namespace swarmfly
