/* The C limit of the throughput benchmark: quadcopter_env's model (docs: model.md sections 2-4) integrated
 * with classical RK4 on the 13-value quaternion state, in plain C on one thread.
 *
 * It does what the env's step kernel does for the physics and nothing else: for every control period and
 * every vehicle, clip the held motor speeds to the motor limits, form the wrench once (zero-order hold), take
 * `substeps` RK4 steps of `h` seconds, renormalising the quaternion after each. No action map, observation,
 * reward, termination check, step counter or reset. quadcopter_env.dynamics.rk4_step computes the same states,
 * to rounding, when this file is built without floating-point contraction (tests/test_c_limit.py says why not
 * always bit for bit).
 *
 * Layout as NumPy's C order: x is (n, 13) [p_N, v_N, q_NC (w, x, y, z), w_C], omega is (n, 4) rad/s in the
 * order (front, left, back, right), params is one packed QuadParams row (mass, arm_length, g, k_force,
 * k_torque, omega_min, omega_max), shared by all vehicles.
 *
 * Built by benchmarks/throughput.py as a shared library (cc -O3 -march=native -ffp-contract=off -shared -fPIC)
 * and called through ctypes; the call overhead (about a microsecond) is outside the timed loop's per-vehicle work. */
#include <math.h>

enum { MASS, ARM, G, K_FORCE, K_TORQUE, OMEGA_MIN, OMEGA_MAX };

typedef struct {
  double thrust_per_mass, alpha_x, alpha_y, alpha_z, gyro, g;
} wrench;

static inline double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Accelerations held over a control period: T/m, M_x/I_t, M_y/I_t, M_z/I_z, (I_z - I_t)/I_t and g. */
static inline wrench wrench_of(const double *omega, const double *p) {
  double lo = p[OMEGA_MIN], hi = p[OMEGA_MAX];
  double f = clip(omega[0], lo, hi), l = clip(omega[1], lo, hi);
  double b = clip(omega[2], lo, hi), r = clip(omega[3], lo, hi);
  f *= f, l *= l, b *= b, r *= r;
  double m = p[MASS], L = p[ARM], k = p[K_FORCE], kt = p[K_TORQUE];
  double i_t = 0.5 * m * L * L, i_z = m * L * L;
  wrench w = {
      .thrust_per_mass = k * (f + l + b + r) / m,
      .alpha_x = k * L * (l - r) / i_t,
      .alpha_y = k * L * (b - f) / i_t,
      .alpha_z = kt * (f + b - l - r) / i_z,
      .gyro = (i_z - i_t) / i_t,
      .g = p[G],
  };
  return w;
}

/* dx/dt of one state under the wrench. */
static inline void derivative(const double *s, const wrench *wr, double *d) {
  double qw = s[6], qx = s[7], qy = s[8], qz = s[9];
  double wx = s[10], wy = s[11], wz = s[12];
  double t = wr->thrust_per_mass;
  d[0] = s[3];
  d[1] = s[4];
  d[2] = s[5];
  /* m r'' = T c_z - m g n_z, c_z the third column of R(q). */
  d[3] = t * 2.0 * (qx * qz + qw * qy);
  d[4] = t * 2.0 * (qy * qz - qw * qx);
  d[5] = t * (1.0 - 2.0 * (qx * qx + qy * qy)) - wr->g;
  /* q' = q (x) (0, w_C) / 2 */
  d[6] = -0.5 * (qx * wx + qy * wy + qz * wz);
  d[7] = 0.5 * (qw * wx + qy * wz - qz * wy);
  d[8] = 0.5 * (qw * wy + qz * wx - qx * wz);
  d[9] = 0.5 * (qw * wz + qx * wy - qy * wx);
  /* Euler's equations, I = diag(I_t, I_t, I_z). */
  d[10] = wr->alpha_x - wr->gyro * wy * wz;
  d[11] = wr->alpha_y + wr->gyro * wx * wz;
  d[12] = wr->alpha_z;
}

static inline void rk4(double *x, const wrench *wr, double h) {
  double k1[13], k2[13], k3[13], k4[13], t[13];
  derivative(x, wr, k1);
  for (int j = 0; j < 13; j++) t[j] = x[j] + 0.5 * h * k1[j];
  derivative(t, wr, k2);
  for (int j = 0; j < 13; j++) t[j] = x[j] + 0.5 * h * k2[j];
  derivative(t, wr, k3);
  for (int j = 0; j < 13; j++) t[j] = x[j] + h * k3[j];
  derivative(t, wr, k4);
  for (int j = 0; j < 13; j++) x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
  double norm = sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]);
  for (int j = 6; j < 10; j++) x[j] /= norm;
}

/* Advance n vehicles by `steps` control periods of `substeps` RK4 steps of h seconds each, in place. */
void c_limit_run(long n, double *x, const double *omega, const double *params, double h, int substeps, long steps) {
  for (long s = 0; s < steps; s++) {
    for (long i = 0; i < n; i++) {
      wrench wr = wrench_of(omega + 4 * i, params);
      for (int k = 0; k < substeps; k++) rk4(x + 13 * i, &wr, h);
    }
  }
}
