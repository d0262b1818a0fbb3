//! Tuning rules for the current and speed loops (used by the built-in preset, usable for any motor).
//!
//! **Current loops: discrete pole-zero cancellation.** With the voltage held over a sample, an
//! `R`-`L` axis sampled at `Ts` is `i_{k+1} = a i_k + b v_k`, `a = e^{−R Ts / L}`, `b = (1 − a)/R`.
//! The PI's zero `1 − Ki Ts / Kp` is placed on the plant pole `a`, and `Kp` puts the closed-loop pole
//! at `p = e^{−ωc Ts}`:
//!
//! `Kp = (1 − p)/b`, `Ki = Kp (1 − a)/Ts`,
//!
//! so a reference step gives exactly `i_k = i* (1 − p^k)` at the samples (a first-order response of
//! bandwidth `ωc`). For `ωc Ts, R Ts / L → 0` this is the continuous rule `Kp = L ωc`, `Ki = R ωc`.
//!
//! **Speed loop: symmetric optimum.** The closed current loop is approximated by a lag `Tσ` (its mean
//! delay `Ts / (1 − p)`); the mechanical plant is the integrator `dω/dt = K iq` with
//! `K = 1.5 np² ψf / J` (electrical rad/s² per A; friction is negligible at this bandwidth). With
//! the spacing factor `a > 1` the symmetric optimum gives crossover `1/(a Tσ)`,
//! `Kp = 1/(a Tσ K)`, `Ti = a² Tσ`, `Ki = Kp / Ti`; the phase margin is
//! `atan(a) − atan(1/a)` (37° for `a = 2`, 62° for `a = 4`).

use crate::error::{check, positive};
use crate::pi::PiGains;
use pmsm_model::{FieldError, Real};

/// PI gains for one current axis by discrete pole-zero cancellation (see the module docs).
///
/// `r` (Ω), `l` (H), `ts` (s) and `bandwidth` `ωc` (rad/s) must be positive and finite.
///
/// ```
/// use foc_controller::tuning::current_pi;
/// let g = current_pi(1.4, 7.58e-3, 500e-6, 1000.0_f64).unwrap();
/// // Near the continuous rule Kp = L ωc = 7.58 Ω, Ki = R ωc = 1400 Ω/s; exactly Ki = (1 − p) R / Ts.
/// assert!((g.kp - 6.245).abs() < 1e-3 && (g.ki - (1.0 - (-0.5_f64).exp()) * 1.4 / 500e-6).abs() < 1e-9);
/// ```
pub fn current_pi<T: Real>(r: T, l: T, ts: T, bandwidth: T) -> Result<PiGains<T>, FieldError> {
    let r = positive("rs", r)?;
    let l = positive("inductance", l)?;
    let ts = positive("sample_time", ts)?;
    let wc = positive("current_bandwidth", bandwidth)?;
    Ok(current_gains(r, l, ts, wc))
}

/// [`current_pi`] for values known to be valid.
pub(crate) fn current_gains<T: Real>(r: T, l: T, ts: T, wc: T) -> PiGains<T> {
    let a = (-r * ts / l).exp();
    let b = (T::one() - a) / r;
    let kp = (T::one() - (-wc * ts).exp()) / b;
    PiGains { kp, ki: kp * (T::one() - a) / ts }
}

/// The mean delay `Ts / (1 − e^{−ωc Ts})` (s) of a current loop tuned by [`current_pi`]: the small
/// time constant `Tσ` that the speed loop sees.
pub fn current_loop_delay<T: Real>(ts: T, bandwidth: T) -> T {
    ts / (T::one() - (-bandwidth * ts).exp())
}

/// Speed PI gains by the symmetric optimum (see the module docs).
///
/// `plant_gain` `K` (rad/s² per A), `t_sigma` `Tσ` (s), and `spacing` `a > 1`.
///
/// ```
/// use foc_controller::tuning::speed_pi_symmetric_optimum;
/// let g = speed_pi_symmetric_optimum(800.0, 1.25e-3, 4.0_f64).unwrap();
/// assert!((g.kp - 0.25).abs() < 1e-12 && (g.ki - 0.25 / 0.02).abs() < 1e-9);
/// ```
pub fn speed_pi_symmetric_optimum<T: Real>(
    plant_gain: T,
    t_sigma: T,
    spacing: T,
) -> Result<PiGains<T>, FieldError> {
    let k = positive("speed_plant_gain", plant_gain)?;
    let t = positive("t_sigma", t_sigma)?;
    let a = check("speed_spacing", spacing, |v| v > T::one(), "finite and > 1")?;
    Ok(speed_gains(k, t, a))
}

/// [`speed_pi_symmetric_optimum`] for values known to be valid.
pub(crate) fn speed_gains<T: Real>(k: T, t: T, a: T) -> PiGains<T> {
    let kp = T::one() / (a * t * k);
    PiGains { kp, ki: kp / (a * a * t) }
}
