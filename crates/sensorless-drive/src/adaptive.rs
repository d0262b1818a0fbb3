//! An EKF that estimates the stator resistance, the magnet flux and the load torque alongside the
//! currents, the speed and the angle: seven states `[iα, iβ, ω, θ, TL, Rs, ψf]`, the speed on the
//! rotor's equation of motion (as [`crate::load`]'s 5-state model), the load and the two parameters
//! random walks, each parameter let move only where the measurements can tell it from the other.
//!
//! **What is observable where.** In steady state the q-axis voltage is `vq = Rs iq + ω (Ld id + ψf)`:
//! one equation for two unknowns, so `Rs` and `ψf` cannot both be estimated at one operating point. The
//! resistance's share `Rs iq` dominates at low speed and needs current; the flux's `ω ψf` dominates at
//! speed. So `Rs` adapts below [`AdaptiveSettings::split_speed`] when the current exceeds
//! [`AdaptiveSettings::min_current`], and `ψf` above that speed while the demagnetising d current's
//! flux stays below three quarters of the magnet's (`−Ld·id < 0.75 ψf`); the other is held (no walk of
//! its own, and no transient at the switch; it still moves through its correlation with the measured
//! states, and with `thermal_ratio` a held `ψf` with `Rs`, see *A magnet that warms with the winding*). In deep field weakening the d
//! flux is mostly the current's, on the iron's curve, and a magnet learnt there took up that curve's
//! errors: at 8000 rpm with the right parameters the angle read −0.37° on average, against −0.02° with
//! `ψf` held there (at half the magnet, the rated load at 4000 rpm, near the voltage limit, lost its
//! learning too: 0.34° rather than 0.21° with `ψf` 10 % low). Each absorbs what the other's error
//! does to the q-axis voltage at the operating point: the model's voltages, and with them the angle,
//! are right where the drive runs, even when the two values are not both the motor's. The load torque
//! is seen through the speed's change against the torque the currents make, wherever the speed is.
//!
//! **What the noise does.** Told the right values, the learnt parameters drift with the sensor's noise,
//! and only with it: at 1000 rpm without load, `Rs` (held there, below the current threshold) ends
//! some 15 % high after 10 s, and 0.4 % without noise; a linear plant on an averaged inverter drifts as
//! much. The drift runs along the line the steady voltages cannot see: in the estimated frame, with the
//! currents held, an `Rs` too high by `ΔRs` adds `ΔRs·id` to the d voltage the model expects, the frame
//! turns by `δ = ΔRs·id / (ω (ψf − (Lq − Ld) id))` until the back-EMF's d component makes up for it,
//! and `ψf` takes up what is left of the q voltage (`Δψf = (Lq − Ld) iq δ − ΔRs iq / ω`; the harness
//! checks both against long runs). So the angle feels the drift in proportion to `id`: at 250 rpm
//! under rated load (MTPA, `id` −1.4 A) 1.29° after 40 s (|mean| + 2σ, 20 seeds). The cause is
//! the filter's: taken at the estimate, the Jacobian carries the innovation just taken, the parameters'
//! gains built from it correlate with the next innovations, which carry the same noise, and their
//! product is a bias of the parameters' updates (Ljung, IEEE TAC 1979, on the EKF as a parameter
//! estimator). [`ParameterLinearisation::TwoSamplesAhead`] takes the columns of `Rs` and `ψf` at the
//! state the filter predicted two samples before, which has seen neither of the last two measurements:
//! on the built-in motor 250 rpm then holds 0.33° for 40 s. Alone, on the 2.2 kW preset of `data/`
//! the parameters drift more with it (`Rs` −11.6 % after 40 s, 0.66°, against −6.3 %, 0.45° at the
//! estimate), a drift of another sign and cause, not found, which the settling below stops (−3.3 %,
//! 0.33°). The fitted settings take both; [`AdaptiveSettings::at_estimate`] is the textbook form.
//!
//! Nothing pulls the parameters back along that line, so a drift goes on for as long as its push
//! does: after 5 min at the estimate the mean angle error is −1.61° on the built-in motor at 250 rpm
//! under rated load (level from about 100 s; |mean| + 2σ 2.03°, 20 seeds) and +0.90° on the 2.2 kW
//! preset at 750 rpm (1.07°, still moving), and the Jacobian taken ahead alone +1.68° on the latter.
//! A held parameter moves through its correlations, by as much as its variance lets it:
//! [`AdaptiveSettings::held_settling`] shrinks that variance while it is held and the other one
//! adapts (a held `ψf` walking with `Rs` about the walk's line), and the fitted settings, with 2 s of
//! it, read |mean| + 2σ 0.26° and 0.38° after the same 5 min (see *A walk gathered while held*).
//! It is slow against a start (14 % of the variance gone after 0.3 s), whose transients correct wrong
//! told values: with the held parameters taken as known from the first sample instead, told `Rs` ×0.7
//! and `ψf` ×0.9 read 1.60° at 250 rpm. While both are held (a start that idles unloaded below the
//! split) nothing is learnt and nothing settles: settling there too cost the unloaded starts of
//! 250 rpm 0.73° after 20 s on one seed of six, where they now read 0.67° at worst over twenty. The
//! figures are in `docs/results.md` ("The parameters' Jacobian taken ahead").
//!
//! **A magnet that warms with the winding.** Below the split `ψf` is held, and heating moves the two
//! along a direction the voltages hardly see there (+1 % of `Rs` with −0.25 % of `ψf` changes `vq` by
//! 0.04 V at 800 rpm on the built-in motor): with `ψf` held exactly, each 1 % the magnet loses reads as
//! about 2 % of `Rs`. With [`AdaptiveSettings::thermal_ratio`] not zero, where `Rs` adapts and `ψf` is
//! held, the walk of `Rs` takes `ψf` along in that ratio. The walk is seen only through what it does to
//! the voltages, `1 + ratio·ωψf/(Rs iq)` of what `Rs`'s own walk does (0.36 at 800 rpm under rated
//! load with the fitted −0.25), so the filter moves `Rs` by about three times the visible part of the drift,
//! and a ratio that is not the motor's leaves `Rs` off by that factor times the magnet's share it got
//! wrong. The fitted −0.25 is the materials' ratio with the magnet as warm as the winding. On the
//! thermal ramp of the harness (`Rs` +50 %, `ψf` −10 % in 60 s, a magnet warming by 80 % of the
//! winding's rise: −0.2), `Rs` at 800 rpm reads 1.71 % off at worst over 20 seeds with it (1.41 % on
//! average), 1.86 % with the ramp's own −0.2 and 3.78 % with −0.3: measured, not derived, and a
//! magnet that warms much less than its winding wants its own ratio. At the estimate, the noise's
//! drift happens to follow the magnet: 2.65 % with `ψf` held.
//!
//! That walk changes the steady voltages by `ΔRs (id, iq + ω·ratio·ψf/Rs)`, and an angle error `δ` by
//! `δ ω (ψf − (Lq − Ld) id, (Lq − Ld) iq)`. Where the two are near parallel, the filter trades one for
//! the other, and the walk takes up the model's small errors as a large change of both parameters and
//! of the angle: on the 2.2 kW preset at 750 rpm under rated load (MTPA, `id` −3.5 A) the sine of the
//! angle between them is 0.13 with the ratio −0.25 (where, ungated, `Rs` ran to half the motor's in
//! 40 s, the angle 2° off, without any noise; 0.32 with −0.2). So a held `ψf` walks with `Rs` only once that sine
//! has stayed above 0.5 for 50 ms (and until it has stayed below 0.4 as long; the verdict is taken only
//! where `Rs` adapts and `ψf` is held, and forgotten at a seed or a fault). The sine is taken at the
//! estimated `Rs` and `ψf`, the motor's, not at the told ones: told `Rs` ×1.3 and `ψf` ×0.95, with the
//! ratio −0.2 the 2.2 kW preset's is 0.77 at the told values, the walk opened, and with 50 mA of noise
//! `Rs` read 15 % low after 40 s (0.95°, against 0.55° at the estimates; 20 seeds). On the built-in motor (`id` about
//! 0) it is 0.97 at every speed, and only the starts' first 0.24 s go without; on the 2.2 kW preset the
//! walk is never taken.
//!
//! **A walk gathered while held.** The walk of `Rs` is sized for heating: the winding keeps warming
//! while `Rs` is held above the split, and when the drive comes back below it `Rs` must catch up
//! within a fraction of a second. While `Rs` adapts at one temperature that walk is noise in the
//! angle: at 100 rpm under rated load, told the right values, the steady error's σ was 0.197°, against
//! 0.128° for the 4-state EKF. So while it adapts `Rs` walks a quarter of it (in σ,
//! [`AdaptiveSettings::q_rs`]); while it is held the full walk ([`AdaptiveSettings::q_rs_held`]) is
//! gathered, its variance added up without entering the covariance, where it would move `Rs` through
//! its correlations, and the sample `Rs` adapts again its variance takes what was gathered (up to
//! `p0_rs`). At 100 rpm σ is then 0.151°; on the thermal ramp `Rs` at 800 rpm reads 1.71 % at worst
//! over 20 seeds, and with the ratio −0.2 2.92 % (the angle 1.32°) with the quarter walk and nothing
//! gathered. A held `ψf` that walks with `Rs` settles too (see *What the noise does*), about the
//! walk's line ([`ekf::Ekf::shear_covariance`]): with its start's variance kept there, at 1000 rpm
//! under rated load the learnt `Rs` had reached +6.6 % after 40 s (0.466°; now +0.5 %, 0.226°, and
//! the same after 5 min). What stays of the 4-state EKF's advantage at 100 rpm is a bias
//! (+0.076° on average, against +0.026°) that both filters share and only the 4-state one's model
//! error hides: without the sensor's noise it reads −0.072° and the adaptive one −0.003°.
//!
//! **Why the equation of motion.** On a speed random walk (the 4-state model's) the estimate trails
//! every acceleration, and the parameters, whose uncertainty is largest when the drive starts, take the
//! lag for their own error: braking a rotor that coasts at −1000 rpm through zero at the current limit,
//! `Rs` read 10 % high and `ψf` 4 % within 10 ms, and the angle then slipped by 24° (a fault with 1 µs
//! of dead time). With the acceleration predicted from the currents, the same start stays within 3°.
//! It needs `J` (a wrong one reads part of an acceleration as load; a steady load is right whatever
//! `J`), which commissioning identifies.
//!
//! **A load that jumps.** The load walks by 5 % of the rated torque per sample, and a rated step of
//! an active load is twenty of those steps at once: the filter explains what it sees by the state
//! that explains it at least cost, and at low speed the resistance's drop `Rs iq` and the back-EMF
//! `ω ψf` lie along the same q voltage, so `Rs`, with a variance of a few percent, takes what the
//! speed should. On the 48 V preset of `data/` (`J` 1.2·10⁻⁴ kg m², the rated step at 225 rpm takes
//! 25 rpm off the rotor per sample) `Rs` fell 13 % in 3 ms, the speed estimate stayed at 30 rpm
//! while the rotor stopped, and 18 of 20 runs faulted; the 4-state EKF, whose speed walks freely,
//! and the 5-state one, whose `Rs` is fixed, faulted none. So below [`LoadJump::below_speed`],
//! where the resistance's drop at the current limit exceeds the back-EMF, and away from the current
//! limit, where the iron's saturation makes innovations of its own ([`LoadJump::below_current`]),
//! each sample asks whether the load jumped one sample before the last, by [`LoadJump::torque`]
//! (σ): the currents do not see a load within a sample, but they see the speed it changed over one,
//! along `h`, the Jacobian's image of that change. The evidence is the log of the ratio of the
//! innovation's likelihoods with the covariance `S + σ²h hᵀ` and with `S`,
//! `(σ²a²/(1 + σ²b) − ln(1 + σ²b))/2` for `a = hᵀS⁻¹y`, `b = hᵀS⁻¹h`; where it exceeds
//! [`LoadJump::evidence`], and the jump that explains the innovation best (`a/b`) is within three
//! of `σ`, the filter takes the sample again from its state before it, with its covariance widened
//! by `σ² g gᵀ` along the jump `g` (the load, and the speed it changed). It happens rarely (the
//! evidence needs an NIS above 4.5, which saves the test's Jacobian on most samples), and costs a
//! second update when it does. The 48 V step then keeps every one of 100 runs (0.323°, |mean| + 2σ;
//! 0.352° with 1 µs of dead time, where the 4-state EKF reads 0.278° and 0.385°), and the built-in
//! motor's fourteen presets read as without it (`docs/results.md`, "A load that jumps").
//!
//! [`AdaptiveEstimator`] implements the drive's [`Estimator`] seam; [`Drive::new`] builds it by default
//! ([`DriveSettings::adaptive`]), in place of the 4-state [`EkfEstimator`](crate::EkfEstimator). The
//! parameters it has learned survive a reseed (a restart after a fault keeps them); the load starts
//! again from zero.
//!
//! [`Drive::new`]: crate::Drive::new
//! [`DriveSettings::adaptive`]: crate::DriveSettings::adaptive

use ekf::Entry::{Any, One, Zero};
use ekf::{Ekf, Innovation, MeasurementModel, Pattern, ProcessModel};
use nalgebra::{SMatrix, SVector};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::params::MotorParams;

use crate::DriveError;
use crate::estimator::{self, EkfEstimatorError, Estimate, Estimator, EstimatorInput, Seed};
use crate::load::{LoadSettings, Mechanics};
use crate::model::{EkfTuning, PmsmModel, Scalar};

/// The state's size and the indices of the load torque and the two parameters.
const N: usize = 7;
const TL: usize = 4;
const RS: usize = 5;
const PSI_F: usize = 6;

/// The fitted [`AdaptiveSettings::thermal_ratio`].
const THERMAL_RATIO: f64 = -0.25;
/// The fitted [`AdaptiveSettings::held_settling`] (s).
const HELD_SETTLING: f64 = 2.0;
/// The fitted [`LoadJump::evidence`] (nats).
const JUMP_EVIDENCE: f64 = 1.0;
/// The fitted [`LoadJump::below_current`], as a fraction of the current limit.
const JUMP_CURRENT: f64 = 0.8;
/// The largest jump, in [`LoadJump::torque`]s, that the filter takes as the load's: the one that
/// explains the innovation best (`hᵀS⁻¹y / hᵀS⁻¹h`, see [`jump_evidence`]) may not exceed it. With
/// 1 µs of dead time, starts of the built-in motor asked for jumps of 26 to 44 N m (4 to 6 of its
/// 6.9 N m) at 100 to 250 rad/s: taken, they moved the steady angle of `load-step` at 1000 rpm by −0.05°
/// to −0.15° (its |mean| + 2σ 0.294° → 0.352°, 20 seeds). The 48 V preset's rated step asks for
/// 1.1 to 3 N m (at most 2.3 of its 1.3 N m).
const JUMP_SPAN: f64 = 3.0;
/// The standard deviation of the fitted walk of `Rs` per sample while it is held, as a fraction of
/// its nameplate value ([`AdaptiveSettings::q_rs_held`]): the pace of the thermal scenario's heating.
const RS_WALK: f64 = 0.0025 / 1.4;
/// How many times the walk of a held `Rs` is larger than the one it takes while it adapts (in σ).
const RS_WALK_HELD_RATIO: f64 = 4.0;

/// How the parameters adapt (variances per sample, speeds electrical).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveSettings<T> {
    /// Random walk of `Rs` per sample while it adapts (Ω²).
    pub q_rs: T,
    /// Random walk of `ψf` per sample while it adapts (Wb²).
    pub q_psi_f: T,
    /// Random walk of `Rs` per sample while it is held (Ω²): gathered, not walked, and added to its
    /// variance when it adapts again, up to `p0_rs` (see *A walk gathered while held*).
    pub q_rs_held: T,
    /// Initial variance of `Rs` (Ω²): how far the nameplate may be off.
    pub p0_rs: T,
    /// Initial variance of `ψf` (Wb²).
    pub p0_psi_f: T,
    /// Speed (rad/s) below which `Rs` adapts and above which `ψf` does, with a ±10 % band of hysteresis.
    pub split_speed: T,
    /// Current amplitude (A) below which `Rs` is held (there is no `Rs i` to see).
    pub min_current: T,
    /// The range the estimates are kept in, as factors of the nameplate values: `(low, high)`.
    pub bounds: (T, T),
    /// Where the filter takes the Jacobian's columns of `Rs` and `ψf` (see *What the noise does*):
    /// two samples ahead in the fitted settings.
    pub linearisation: ParameterLinearisation,
    /// The relative change of `ψf` that heating brings with a relative change of `Rs` (`0` to `−1`):
    /// while `ψf` is held and `Rs` adapts, and the walk can be told from an angle error, `ψf` walks with
    /// `Rs` in this ratio, so that a magnet that warms with the winding is followed where it cannot be
    /// seen apart from `Rs`. It is the motor's: an NdFeB magnet's −0.1 %/K against copper's +0.39 %/K
    /// makes the fitted −0.25 if the magnet warms as much as the winding. On the harness's thermal
    /// scenario (`Rs` +50 % with `ψf` −10 %, a magnet warming by 80 % of the winding's rise: −0.2) `Rs`
    /// at 800 rpm reads 1.71 % off at worst over 20 seeds with −0.25, 1.86 % with −0.2 and 3.78 % with
    /// −0.3; `0` holds `ψf` (see *A magnet that warms with the winding*).
    pub thermal_ratio: T,
    /// The time (s) over which a held parameter's variance falls by `e` (its correlations with the
    /// other states by `√e`) while the other parameter adapts, down to a floor of 0.02 % of its
    /// nameplate value (σ); 2 s fitted, `0` keeps it. A held parameter keeps moving through its
    /// correlations, and with its variance kept it moves along the line the steady voltages cannot see
    /// for as long as anything pushes it (see *What the noise does*).
    pub held_settling: T,
    /// The load torque's and the speed's noises ([`LoadSettings`]).
    pub load: LoadSettings<T>,
    /// The jump of the load the filter tests each sample for at low speed (see *A load that jumps*):
    /// [`LoadJump::fitted`] in the fitted settings, `None` tests for none.
    pub load_jump: Option<LoadJump<T>>,
}

impl<T: Scalar> AdaptiveSettings<T> {
    /// Settings for a motor of nameplate `motor`, maximum speed `max_speed_rpm`, current limit
    /// `max_current` (A) and rated torque `rated_torque` (N m), sampled at 500 µs: `Rs` known to ±35 %,
    /// `ψf` to ±16 % (one standard deviation); random walks of 0.045 % of `Rs` and 0.065 % of `ψf` per
    /// sample while each adapts, and of 0.18 % of `Rs` per sample gathered while it is held (see *A walk
    /// gathered while held*), which let `Rs` catch up in some 0.2 s after a held spell and `ψf` settle
    /// in about 0.25 s (fast enough for a magnet that loses 10 % in a minute, `Scenario::thermal` of the
    /// harness; with a quarter of that walk `ψf` lags such a drift and the lag reads as 4.8 % of `Rs` at
    /// low speed); the split at 30 % of the maximum speed (628 rad/s, 1200 rpm on the built-in motor); `Rs` held below a fifteenth of the current limit; the estimates kept
    /// within ×0.5…×2; the parameters' Jacobian two samples ahead, a held `ψf` walking with `Rs` in the
    /// ratio −0.25 and a held parameter's variance settling over 2 s, which hold the learnt parameters
    /// for minutes where the textbook form drifts ([`AdaptiveSettings::at_estimate`], see *What the
    /// noise does*); the load as [`LoadSettings::for_rated_torque`], tested for jumps as
    /// [`LoadJump::fitted`]. The walk of `Rs` while it adapts is a quarter (in σ) of the one it
    /// gathers: its noise is the angle's at low speed (at 100 rpm under rated load the steady error's
    /// σ is 0.152° with it, 0.197° with the gathered one walked).
    pub fn fitted(motor: &MotorParams<T>, max_speed_rpm: T, max_current: T, rated_torque: T) -> Self {
        let (rs, psi) = (motor.rs(), motor.psi_f());
        let sq = |v: T| v * v;
        let omega_max = max_speed_rpm * T::of(core::f64::consts::PI / 30.0) * motor.np();
        Self {
            q_rs: sq(T::of(RS_WALK / RS_WALK_HELD_RATIO) * rs),
            q_psi_f: sq(T::of(4e-5 / 0.061_466_666_666_666_67) * psi),
            q_rs_held: sq(T::of(RS_WALK) * rs),
            p0_rs: sq(T::of(0.5 / 1.4) * rs),
            p0_psi_f: sq(T::of(0.01 / 0.061_466_666_666_666_67) * psi),
            split_speed: T::of(0.3) * omega_max,
            min_current: max_current / T::of(15.0),
            bounds: (T::of(0.5), T::of(2.0)),
            linearisation: ParameterLinearisation::TwoSamplesAhead,
            thermal_ratio: T::of(THERMAL_RATIO),
            held_settling: T::of(HELD_SETTLING),
            load: LoadSettings::for_rated_torque(rated_torque),
            load_jump: Some(LoadJump::fitted(motor, max_current)),
        }
    }

    /// These settings with the filter's textbook form, the default before 0.2: the Jacobian's columns
    /// of `Rs` and `ψf` taken at the estimate, a held `ψf` not moved with `Rs` (`thermal_ratio` 0), a
    /// held parameter's variance kept (`held_settling` 0), one walk of `Rs`, `q_rs_held`'s, taken
    /// while it adapts and gathered nowhere (`q_rs_held` 0), and no test for a jump of the load
    /// (`load_jump` `None`). Its learnt parameters drift with the sensor's noise, for minutes on end
    /// (see *What the noise does*); it is kept to compare against.
    ///
    /// ```
    /// use sensorless_drive::adaptive::{AdaptiveSettings, ParameterLinearisation};
    /// let fitted = AdaptiveSettings::<f64>::chbeb2009();
    /// let s = fitted.at_estimate();
    /// assert_eq!((s.linearisation, s.thermal_ratio, s.held_settling), (ParameterLinearisation::AtEstimate, 0.0, 0.0));
    /// assert_eq!((s.q_rs, s.q_rs_held, s.load_jump), (fitted.q_rs_held, 0.0, None));
    /// ```
    #[must_use]
    pub fn at_estimate(mut self) -> Self {
        self.linearisation = ParameterLinearisation::AtEstimate;
        self.thermal_ratio = T::zero();
        self.held_settling = T::zero();
        self.q_rs = self.q_rs_held;
        self.q_rs_held = T::zero();
        self.load_jump = None;
        self
    }

    /// These settings, whose random walks are per sample of `from` seconds ([`AdaptiveSettings::fitted`]:
    /// 500 µs), for samples of `to` seconds, as `EkfTuning::resampled` does the filter's: the same
    /// settling times at another sampling period.
    ///
    /// ```
    /// use sensorless_drive::adaptive::AdaptiveSettings;
    /// let s = AdaptiveSettings::<f64>::chbeb2009();
    /// let fast = s.resampled(500e-6, 100e-6);
    /// assert!((fast.q_rs - s.q_rs / 5.0).abs() < 1e-12 * s.q_rs);
    /// assert_eq!((fast.p0_rs, fast.split_speed), (s.p0_rs, s.split_speed));
    /// ```
    #[must_use]
    pub fn resampled(mut self, from: T, to: T) -> Self {
        let r = to / from;
        self.q_rs *= r;
        self.q_psi_f *= r;
        self.q_rs_held *= r;
        self.load = self.load.resampled(from, to);
        self
    }

    /// These settings, fitted to the nameplate `from`, for the nameplate `to`: the variances of `Rs`
    /// and `ψf` scaled with the squares of the values, and the load's jump as [`LoadJump::refitted`]
    /// (the speeds, the current and the load's noises are not the winding's and stay).
    ///
    /// ```
    /// use pmsm_model::params::{MotorParams, MotorSpec};
    /// use sensorless_drive::adaptive::AdaptiveSettings;
    /// let m = MotorParams::<f64>::chbeb2009();
    /// let hot = MotorParams::new(MotorSpec { rs: 2.0 * m.rs(), ..m.spec() }).unwrap();
    /// let s = AdaptiveSettings::<f64>::chbeb2009().refitted(&m, &hot);
    /// assert!((s.p0_rs - 4.0 * AdaptiveSettings::<f64>::chbeb2009().p0_rs).abs() < 1e-12);
    /// ```
    #[must_use]
    pub fn refitted(mut self, from: &MotorParams<T>, to: &MotorParams<T>) -> Self {
        let sq = |v: T| v * v;
        let (r, f) = (sq(to.rs() / from.rs()), sq(to.psi_f() / from.psi_f()));
        self.q_rs *= r;
        self.q_rs_held *= r;
        self.p0_rs *= r;
        self.q_psi_f *= f;
        self.p0_psi_f *= f;
        self.load_jump = self.load_jump.map(|j| j.refitted(from, to));
        self
    }

    /// [`AdaptiveSettings::fitted`] to the built-in motor (4000 rpm, 15 A, 3.3 N m): `Rs` within
    /// 0.5 Ω, `ψf` within 10 mWb, the split at 628 rad/s, `Rs` held below 1 A.
    pub fn chbeb2009() -> Self {
        Self::fitted(&MotorParams::chbeb2009(), T::of(4000.0), T::of(15.0), T::of(3.3))
    }

    /// Checks every setting; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] for a negative or non-finite variance, a non-positive speed or current, or
    /// bounds that do not contain 1.
    pub fn validate(&self) -> Result<(), FieldError> {
        use pmsm_model::error::{non_negative, positive};
        non_negative("q_rs", self.q_rs)?;
        non_negative("q_psi_f", self.q_psi_f)?;
        non_negative("q_rs_held", self.q_rs_held)?;
        positive("p0_rs", self.p0_rs)?;
        positive("p0_psi_f", self.p0_psi_f)?;
        positive("split_speed", self.split_speed)?;
        positive("min_current", self.min_current)?;
        let (lo, hi) = self.bounds;
        if !(lo > T::zero() && lo <= T::one()) {
            return Err(FieldError::new("bounds.low", lo.to_f64(), "in (0, 1]"));
        }
        if !(hi >= T::one() && Float::is_finite(hi)) {
            return Err(FieldError::new("bounds.high", hi.to_f64(), "finite and >= 1"));
        }
        if !(self.thermal_ratio >= -T::one() && self.thermal_ratio <= T::zero()) {
            return Err(FieldError::new("thermal_ratio", self.thermal_ratio.to_f64(), "in [-1, 0]"));
        }
        if !(self.held_settling >= T::zero() && Float::is_finite(self.held_settling)) {
            return Err(FieldError::new("held_settling", self.held_settling.to_f64(), "finite and >= 0"));
        }
        if let Some(jump) = &self.load_jump {
            jump.validate().map_err(|e| e.within("load_jump"))?;
        }
        self.load.validate().map_err(|e| e.within("load"))
    }
}

/// The jump of the load torque that [`AdaptiveEstimator`] tests each sample for, where a change of the
/// speed hides behind the resistance's drop (see *A load that jumps* in the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadJump<T> {
    /// The jump's standard deviation (N m).
    pub torque: T,
    /// The electrical speed (rad/s) below which the filter tests for it.
    pub below_speed: T,
    /// The current amplitude (A) below which the filter tests for it.
    pub below_current: T,
    /// The evidence (nats: the log of the likelihood ratio of the sample's innovation, with the jump
    /// against without) beyond which the filter takes the jump.
    pub evidence: T,
}

impl<T: Scalar> LoadJump<T> {
    /// For a motor of nameplate `motor` and current limit `max_current` (A): a jump as large as the
    /// magnet's torque at the current limit (`1.5·np·ψf·I`, one standard deviation: the most a load
    /// can take from the drive), tested below the speed at which the back-EMF `ω ψf` equals the
    /// resistance's drop at the current limit `Rs·I` (342 rad/s, 653 rpm on the built-in motor) and
    /// below 80 % of the current limit, and taken on 1 nat of evidence. Near the limit the iron
    /// saturates and the model's inductances are off: in the 2.2 kW preset's open-phase sweep 200 of
    /// the 374 jumps taken were there (at 14 to 16 A of 16), asking for 40 to 74 N m (3 to 5 times its
    /// rated torque), and they took the sweep's right names from 490 of 540 to 478. On the 48 V preset's rated step at 225 rpm (100 seeds), evidence of
    /// 0.5 to 1.5 nats kept every run, 2 nats faulted 8; a jump of half that torque faulted one, of a
    /// quarter 38.
    ///
    /// ```
    /// use pmsm_model::params::MotorParams;
    /// use sensorless_drive::adaptive::LoadJump;
    /// let j = LoadJump::<f64>::fitted(&MotorParams::chbeb2009(), 15.0);
    /// assert!((j.torque - 1.5 * 5.0 * 0.0614667 * 15.0).abs() < 1e-3);
    /// assert!((j.below_speed - 1.4 * 15.0 / 0.0614667).abs() < 1e-2);
    /// assert!(j.validate().is_ok());
    /// ```
    pub fn fitted(motor: &MotorParams<T>, max_current: T) -> Self {
        Self {
            torque: T::of(1.5) * motor.np() * motor.psi_f() * max_current,
            below_speed: motor.rs() * max_current / motor.psi_f(),
            below_current: T::of(JUMP_CURRENT) * max_current,
            evidence: T::of(JUMP_EVIDENCE),
        }
    }

    /// This jump, fitted to the nameplate `from`, for the nameplate `to`: the torque with `ψf`, the
    /// speed with `Rs/ψf`.
    #[must_use]
    pub fn refitted(mut self, from: &MotorParams<T>, to: &MotorParams<T>) -> Self {
        let flux = to.psi_f() / from.psi_f();
        self.torque *= flux;
        self.below_speed *= to.rs() / from.rs() / flux;
        self
    }

    /// Checks every setting; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] for a non-positive or non-finite torque, a negative or non-finite speed,
    /// current or evidence.
    pub fn validate(&self) -> Result<(), FieldError> {
        use pmsm_model::error::{non_negative, positive};
        positive("torque", self.torque)?;
        non_negative("below_speed", self.below_speed)?;
        non_negative("below_current", self.below_current)?;
        non_negative("evidence", self.evidence)?;
        Ok(())
    }

    /// The innovation's NIS below which no jump can reach [`LoadJump::evidence`]: the evidence of a
    /// jump of any size along any direction is at most `(t − 1 − ln t)/2` for the innovation's
    /// squared length `t` along that direction, and `t` is at most the NIS. It saves the test's
    /// Jacobian on most samples.
    fn least_nis(&self) -> T {
        // Newton's steps on the convex `x − 1 − ln x − 2λ` from a start beyond the root stay beyond it
        // and fall to it (at 0 evidence, a double root at 1, by halves).
        let target = T::of(2.0) * self.evidence;
        let mut x = T::of(3.0) + T::of(2.0) * target;
        for _ in 0..64 {
            let f = x - T::one() - Float::ln(x) - target;
            if !(f > T::zero()) {
                break;
            }
            x = x - f / (T::one() - T::one() / x);
        }
        x
    }
}

/// The evidence (nats) of a jump with variance `variance` along the measurement's direction `h`, for
/// an innovation `y` of covariance `S`, given `a = hᵀS⁻¹y` and `b = hᵀS⁻¹h`: the log of the ratio of
/// the innovation's likelihoods with the covariance `S + variance·h hᵀ` and with `S` (by the matrix
/// determinant lemma and Sherman–Morrison, without a second update).
fn jump_evidence<T: Scalar>(a: T, b: T, variance: T) -> T {
    let widened = T::one() + variance * b;
    T::of(0.5) * (variance * a * a / widened - Float::ln(widened))
}

/// Where [`AdaptiveEstimator`] takes the Jacobian's columns of `Rs` and `ψf` (see the module
/// documentation, *What the noise does*).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ParameterLinearisation {
    /// At the estimate, as every other column: the filter's textbook form, whose noise biases the
    /// parameters' updates.
    AtEstimate,
    /// At the state as the filter predicted it two samples before, which has seen neither of the last
    /// two measurements: two predictions and a second Jacobian more per sample (the default).
    #[default]
    TwoSamplesAhead,
}

/// The seven-state model: the drive's 4-state electrical map with `Rs` and `ψf` taken from the state,
/// and the speed on the equation of motion with the state's load torque and magnet flux.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveModel<T: Copy> {
    nominal: PmsmModel<T>,
    mechanics: Mechanics<T>,
    /// Where the columns of `Rs` and `ψf` in the Jacobian are taken, if not at the state predicted from:
    /// a prediction of that state made two samples earlier (see *What the noise does*).
    linearisation: Option<SVector<T, N>>,
}

impl<T: Scalar> AdaptiveModel<T> {
    /// The 4-state electrical model at the nameplate's `Rs` and `ψf` (the state's replace them at each
    /// step): where the inductances the drive believes are.
    pub fn nameplate(&self) -> &PmsmModel<T> {
        &self.nominal
    }

    fn of(motor: &MotorParams<T>, tuning: &EkfTuning<T>) -> Result<Self, FieldError> {
        Ok(Self {
            nominal: PmsmModel::tuned(motor, tuning)?,
            mechanics: Mechanics::of(motor),
            linearisation: None,
        })
    }

    /// The 4-state model at the state's `Rs` and `ψf`. On the d-axis flux curve
    /// (`EkfTuning::d_axis_flux`) the state's `ψf` is the magnet's, and the curve's tangent adds the
    /// iron's share at the estimated d current: the learned magnet moves the curve, and the curve
    /// gives the incremental `Ld` the field weakening needs.
    #[inline]
    fn at(&self, x: &SVector<T, N>) -> PmsmModel<T> {
        self.nominal.with_resistance_and_flux(x[RS], x[PSI_F] + self.nominal.d_axis_offset())
    }

    /// Takes the d-axis curve's tangent at the d current of `x` (nothing without a curve).
    #[inline]
    fn schedule(&mut self, x: &SVector<T, N>) {
        self.nominal.follow_d_axis(&SVector::<T, 4>::new(x[0], x[1], x[2], x[3]));
    }

    /// One sample: the electrical map at the state's speed (with the derivatives of the currents with
    /// respect to `Rs` and `ψf`), then the speed and the angle advanced by the acceleration at the
    /// start, as [`crate::load`]'s model does.
    #[inline]
    fn step(&self, x: &SVector<T, N>, u: &SVector<T, 2>, dt: T) -> (SVector<T, N>, SMatrix<T, N, N>) {
        let head = [x[0], x[1], x[2], x[3]];
        let (y, f, p) = self.at(x).propagate_with_parameters(head, [u[0], u[1]], dt);
        let (a, da) = self.mechanics.acceleration(head, x[TL], x[PSI_F]);
        let half = T::of(0.5) * dt * dt;
        let mut jac = SMatrix::<T, N, N>::identity();
        for (r, row) in f.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                jac[(r, c)] = *v;
            }
        }
        for (r, row) in p.iter().enumerate() {
            jac[(r, RS)] = row[0];
            jac[(r, PSI_F)] = row[1];
        }
        // The acceleration's derivatives, by column: iα, iβ, ω, θ, TL and ψf (`Rs` does not enter).
        for (c, d) in [0, 1, 2, 3, TL, PSI_F].into_iter().zip(da) {
            jac[(2, c)] += dt * d;
            jac[(3, c)] += half * d;
        }
        (Self::assembled(x, y, a, dt), jac)
    }

    /// [`step`](Self::step)'s prediction without the Jacobian.
    #[inline]
    fn advance(&self, x: &SVector<T, N>, u: &SVector<T, 2>, dt: T) -> SVector<T, N> {
        let head = [x[0], x[1], x[2], x[3]];
        let y = self.at(x).propagate(head, [u[0], u[1]], dt, None);
        let (a, _) = self.mechanics.acceleration(head, x[TL], x[PSI_F]);
        Self::assembled(x, y, a, dt)
    }

    /// The state after a sample: the electrical map's currents `y`, the speed and angle advanced by the
    /// acceleration `a`, the load and the parameters as they were in `x`.
    #[inline]
    fn assembled(x: &SVector<T, N>, y: [T; 4], a: T, dt: T) -> SVector<T, N> {
        let (omega, theta) = Mechanics::advance(x[2], y[3], a, dt);
        SVector::<T, N>::from([y[0], y[1], omega, theta, x[TL], x[RS], x[PSI_F]])
    }

    /// The Jacobian at `x`, but for the columns of `Rs` and `ψf`, which are taken at the linearisation
    /// point when one is set.
    #[inline]
    fn linearised(&self, x: &SVector<T, N>, u: &SVector<T, 2>, dt: T) -> (SVector<T, N>, SMatrix<T, N, N>) {
        let (y, mut jac) = self.step(x, u, dt);
        if let Some(at) = &self.linearisation {
            let (_, there) = self.step(at, u, dt);
            for r in 0..N {
                jac[(r, RS)] = there[(r, RS)];
                jac[(r, PSI_F)] = there[(r, PSI_F)];
            }
        }
        (y, jac)
    }
}

impl<T: Scalar> ProcessModel<T, N, 2> for AdaptiveModel<T> {
    /// The 4-state map's structure, the equation of motion's row for the speed and the angle (the load
    /// and `ψf` through the torque; `Rs` not at all), and random walks (identity rows) for the load and
    /// the parameters.
    const PROCESS_PATTERN: Pattern<N, N> = Pattern::from_rows([
        [Any, Any, Any, Any, Zero, Any, Any],
        [Any, Any, Any, Any, Zero, Any, Any],
        [Any, Any, Any, Any, Any, Zero, Any],
        [Any, Any, Any, Any, Any, Zero, Any],
        [Zero, Zero, Zero, Zero, One, Zero, Zero],
        [Zero, Zero, Zero, Zero, Zero, One, Zero],
        [Zero, Zero, Zero, Zero, Zero, Zero, One],
    ]);

    fn predict(&self, x: &SVector<T, N>, u: &SVector<T, 2>, dt: T) -> SVector<T, N> {
        self.advance(x, u, dt)
    }

    fn process_jacobian(&self, x: &SVector<T, N>, u: &SVector<T, 2>, dt: T) -> SMatrix<T, N, N> {
        self.linearised(x, u, dt).1
    }

    /// The 4-state block is the model's exact Jacobian, and so are the columns of `Rs` and `ψf` for
    /// [`Discretisation::Exact`](crate::Discretisation::Exact) (central differences for the others):
    /// see `PmsmModel::propagate_with_parameters`. The equation of motion's entries are exact. With
    /// [`ParameterLinearisation::TwoSamplesAhead`] [`AdaptiveEstimator`] sets a linearisation point,
    /// and the columns of `Rs` and `ψf` are then the map's derivative there.
    #[inline]
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, N>,
        u: &SVector<T, 2>,
        dt: T,
    ) -> (SVector<T, N>, SMatrix<T, N, N>) {
        self.linearised(x, u, dt)
    }
}

impl<T: Scalar> MeasurementModel<T, N, 2> for AdaptiveModel<T> {
    const MEASUREMENT_PATTERN: Pattern<2, N> = Pattern::selection(0);

    fn measure(&self, x: &SVector<T, N>) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[0], x[1])
    }

    fn measurement_jacobian(&self, _x: &SVector<T, N>) -> SMatrix<T, 2, N> {
        SMatrix::<T, 2, N>::from_fn(|r, c| if r == c { T::one() } else { T::zero() })
    }
}

/// The coupled walk's `ψf` per `Rs` (Wb/Ω), `thermal_ratio·ψf/Rs` at `(Rs, ψf)`: the nameplate's for
/// the walk itself, the estimates' for the gate that judges it.
fn coupled_walk<T: Scalar>(s: &AdaptiveSettings<T>, (rs, psi_f): (T, T)) -> T {
    s.thermal_ratio * psi_f / rs
}

/// The demagnetising d current (A) beyond which `ψf` is held: where `−Ld·id` reaches three quarters of
/// the nameplate's `ψf` (see the module documentation).
fn weakening_current<T: Scalar>(motor: &MotorParams<T>) -> T {
    T::of(0.75) * motor.psi_f() / motor.ld()
}

/// The sine, between the coupled walk's and an angle error's voltages, above which a held `ψf` may walk
/// with `Rs` (30°), and below which it may not (about 24°): see [`coupling_sine`].
const COUPLING_ON: f64 = 0.5;
const COUPLING_OFF: f64 = 0.4;
/// How long (s) the sine's verdict must hold before the coupling follows it: about the settling time
/// of `Rs`'s walk. A walk does harm only by going far, which takes seconds; a transient of the
/// currents (a speed change, a start) is shorter and would otherwise switch the walk's shape back and
/// forth: on the built-in motor each deceleration to 800 rpm of the thermal ramp dips below the sine,
/// and switching there took `Rs` at 800 rpm from 2.7 % to 4.0 % off at worst.
const COUPLING_DEBOUNCE: f64 = 0.05;

/// The floor of a held parameter's standard deviation under [`AdaptiveSettings::held_settling`], as a
/// fraction of its nameplate value.
const HELD_FLOOR: f64 = 2e-4;

/// The floor of a held `ψf`'s spread about the coupled walk's line under
/// [`AdaptiveSettings::held_settling`] (σ, as a fraction of its nameplate value): a hundredth of
/// [`HELD_FLOOR`], so that it then moves with `Rs` in the walk's ratio and hardly otherwise. With the
/// spread held at `HELD_FLOOR` itself, the built-in motor at 1000 rpm under rated load read `Rs`
/// +2.55 % and 0.305° after 40 s (20 seeds), against +0.52 % and 0.226°: there the walk is near the
/// line the steady voltages cannot see, and what `ψf` keeps of its own lets it wander along it.
const COUPLED_FLOOR: f64 = 2e-6;

/// The debounced verdict of [`coupling_sine`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coupling<T> {
    /// Whether a held `ψf` walks with `Rs` where the gate allows it.
    separable: bool,
    /// How long (s) the sine's verdict has differed from `separable`.
    pending: T,
}

impl<T: Scalar> Coupling<T> {
    fn none() -> Self {
        Self { separable: false, pending: T::zero() }
    }

    fn follow(&mut self, verdict: bool, dt: T) {
        if verdict == self.separable {
            self.pending = T::zero();
        } else {
            self.pending += dt;
            if self.pending >= T::of(COUPLING_DEBOUNCE) {
                *self = Self { separable: verdict, pending: T::zero() };
            }
        }
    }
}

/// The squared sine of the angle between the steady dq voltages that an angle error and the coupled
/// walk of `Rs` and `ψf` ([`AdaptiveSettings::thermal_ratio`]) change, at speed `omega` (rad/s,
/// electrical), the dq currents the drive holds, the estimated `ψf`, `saliency = Lq − Ld` and
/// `along = ratio·ψf/Rs` (the walk's `ψf` per `Rs`, at the estimated values).
///
/// In the estimated frame, with the currents held, an angle error `δ` changes the steady voltages by
/// `δ ω (ψf − (Lq − Ld) id, (Lq − Ld) iq)`, and a step `ΔRs` of the walk by `ΔRs (id, iq + ω along)`.
/// Where the two are near parallel the filter trades one for the other, and the walk takes up the
/// model's small errors as a large change of both parameters and of the angle: on the 2.2 kW preset at
/// 750 rpm under rated load (MTPA, `id` −3.5 A) the sine is 0.32 with the ratio −0.2 (0.13 with
/// −0.25, where `Rs` ran to half the motor's in 40 s, 2° off, without any noise, before the gate). An
/// `Rs` walk alone, `(id, iq)`, is 1.0 there; on the built-in motor (`id` = 0) every walk's is 0.97.
/// One (nothing to confuse) where either vector vanishes. The caller takes `along` at the estimates,
/// not at the told values (see the module documentation).
fn coupling_sine<T: Scalar>(omega: T, i_d: T, i_q: T, psi_f: T, saliency: T, along: T) -> T {
    let (ad, aq) = (omega * (psi_f - saliency * i_d), omega * saliency * i_q);
    let (cd, cq) = (i_d, i_q + omega * along);
    let cross = ad * cq - aq * cd;
    let norms = (ad * ad + aq * aq) * (cd * cd + cq * cq);
    if norms > T::zero() { cross * cross / norms } else { T::one() }
}

/// Which parameters adapt now, and whether a held `ψf` walks with `Rs`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Gate {
    rs: bool,
    psi_f: bool,
    coupled: bool,
}

/// The sensorless estimator with online `Rs`, `ψf` and load torque (see the module documentation).
///
/// ```
/// use sensorless_drive::adaptive::{AdaptiveEstimator, AdaptiveSettings};
/// use sensorless_drive::{DriveSettings, Estimator};
///
/// let s = DriveSettings::<f64>::chbeb2009();
/// let mut e = AdaptiveEstimator::new(&s.motor, s.ekf, AdaptiveSettings::chbeb2009())?;
/// assert_eq!(e.parameters(), (s.motor.rs(), s.motor.psi_f()));
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
#[derive(Debug, Clone)]
pub struct AdaptiveEstimator<T: Scalar> {
    model: AdaptiveModel<T>,
    tuning: EkfTuning<T>,
    settings: AdaptiveSettings<T>,
    nominal: (T, T),
    filter: Ekf<T, N, 2>,
    gate: Gate,
    nis: Option<T>,
    /// Samples rejected by the innovation gate since the last accepted one.
    rejected: u16,
    /// `Rs`, `ψf` and their variances at the last seed: what a fault takes the estimates back to.
    at_seed: [T; 4],
    /// The demagnetising d current (A) beyond which `ψf` is held: `0.75 ψf / Ld` of the nameplate.
    weakening_current: T,
    /// `Lq − Ld` of the nameplate (H), for [`coupling_sine`].
    saliency: T,
    coupling: Coupling<T>,
    /// The prediction of the estimate now made at the last sample (before its measurement), from which
    /// the next sample's linearisation point is predicted.
    ahead: Option<SVector<T, N>>,
    /// The variance (Ω²) `Rs` has gathered while held, added to its own when it adapts again.
    gathered: T,
    /// [`LoadJump::least_nis`] of the settings' jump.
    jump_nis: T,
    /// The load jumps taken.
    jumps: u32,
}

impl<T: Scalar> AdaptiveEstimator<T> {
    /// The estimator for `motor` (its nameplate `Rs` and `ψf` are where the estimates start).
    ///
    /// # Errors
    /// `ekf.*` or `adaptive.*` for settings out of range, or a motor the model cannot use.
    pub fn new(
        motor: &MotorParams<T>,
        tuning: EkfTuning<T>,
        settings: AdaptiveSettings<T>,
    ) -> Result<Self, DriveError> {
        tuning.validate().map_err(|e| e.within("ekf"))?;
        settings.validate().map_err(|e| e.within("adaptive"))?;
        let model = AdaptiveModel::of(motor, &tuning).map_err(|e| e.within("ekf"))?;
        let gate = Gate { rs: false, psi_f: false, coupled: false };
        let zero = T::zero();
        let x0 = SVector::<T, N>::from([zero, zero, zero, zero, zero, motor.rs(), motor.psi_f()]);
        let nominal = (motor.rs(), motor.psi_f());
        let p0 = Self::covariance(
            &tuning,
            &settings,
            tuning.min_seed_sigma,
            None,
            (settings.p0_rs, settings.p0_psi_f),
        );
        let q = Self::process_noise(&tuning, &settings, nominal, gate);
        let filter = Ekf::new(x0, p0, q, tuning.measurement_noise())?;
        let at_seed = [motor.rs(), motor.psi_f(), settings.p0_rs, settings.p0_psi_f];
        let weakening_current = weakening_current(motor);
        Ok(Self {
            model,
            tuning,
            settings,
            nominal,
            filter,
            gate,
            nis: None,
            rejected: 0,
            at_seed,
            weakening_current,
            saliency: motor.lq() - motor.ld(),
            coupling: Coupling::none(),
            ahead: None,
            gathered: T::zero(),
            jump_nis: settings.load_jump.map_or(T::zero(), |j| j.least_nis()),
            jumps: 0,
        })
    }

    /// The estimates `(Rs, ψf)` now.
    pub fn parameters(&self) -> (T, T) {
        let x = self.filter.state();
        (x[RS], x[PSI_F])
    }

    /// The estimated load torque (N m): what the equation of motion needs besides the currents' torque
    /// and the friction.
    pub fn load_torque(&self) -> T {
        self.filter.state()[TL]
    }

    /// Whether `Rs` and `ψf` adapt at this sample: `(rs, psi_f)`.
    pub fn adapting(&self) -> (bool, bool) {
        (self.gate.rs, self.gate.psi_f)
    }

    /// How many samples the filter has taken again with a jump of the load since it was built (see
    /// *A load that jumps*).
    pub fn load_jumps(&self) -> u32 {
        self.jumps
    }

    /// The filter.
    pub fn filter(&self) -> &Ekf<T, N, 2> {
        &self.filter
    }

    /// The seven-state model.
    pub fn model(&self) -> &AdaptiveModel<T> {
        &self.model
    }

    /// The process noise with the gate `g`; where it couples them, the walk of `Rs` takes `ψf` along in
    /// [`AdaptiveSettings::thermal_ratio`] (a rank-one block: one walk, two parameters).
    fn process_noise(
        t: &EkfTuning<T>,
        s: &AdaptiveSettings<T>,
        nominal: (T, T),
        g: Gate,
    ) -> SMatrix<T, N, N> {
        let on = |yes: bool, q: T| if yes { q } else { T::zero() };
        let mut q = SMatrix::from_diagonal(&SVector::<T, N>::from([
            t.q_current,
            t.q_current,
            s.load.q_speed,
            t.q_angle,
            s.load.q_load,
            on(g.rs, s.q_rs),
            on(g.psi_f, s.q_psi_f),
        ]));
        if g.coupled {
            let along = coupled_walk(s, nominal);
            q[(PSI_F, PSI_F)] = along * along * s.q_rs;
            q[(RS, PSI_F)] = along * s.q_rs;
            q[(PSI_F, RS)] = along * s.q_rs;
        }
        q
    }

    fn covariance(
        t: &EkfTuning<T>,
        s: &AdaptiveSettings<T>,
        sigma: T,
        speed_sigma: Option<T>,
        parameters: (T, T),
    ) -> SMatrix<T, N, N> {
        let p_speed = speed_sigma.map_or(t.p0_speed, |s| s * s);
        SMatrix::from_diagonal(&SVector::<T, N>::from([
            t.p0_current,
            t.p0_current,
            p_speed,
            sigma * sigma,
            s.load.p0_load,
            parameters.0,
            parameters.1,
        ]))
    }

    /// The gate at state `x`, with ±10 % of hysteresis around the split speed; `dt` (s) since the last
    /// sample debounces the coupling.
    fn gate_at(&mut self, x: &SVector<T, N>, dt: T) -> Gate {
        let s = &self.settings;
        let w = Float::abs(x[2]);
        let band = T::of(0.1) * s.split_speed;
        let low = if self.gate.rs { w < s.split_speed + band } else { w < s.split_speed - band };
        let high = if self.gate.psi_f { w > s.split_speed - band } else { w > s.split_speed + band };
        // Squares rather than `hypot`, a library call: the same decision but for rounding at the limit.
        let current = x[0] * x[0] + x[1] * x[1] > s.min_current * s.min_current;
        // In deep field weakening the d flux is mostly the d current's, on the iron's curve, whose
        // errors the magnet would take up: `ψf` is learnt only while that flux is below 3/4 of the magnet.
        let (sn, cs) = pmsm_model::series::sin_cos(x[3]);
        let i_d = cs * x[0] + sn * x[1];
        let magnet = -i_d < self.weakening_current;
        let (rs, psi_f) = (low && current, high && magnet);
        // The verdict is taken only where the coupling applies, and kept elsewhere.
        if rs && !psi_f && s.thermal_ratio != T::zero() {
            let i_q = cs * x[1] - sn * x[0];
            // Whether the walk can be told from an angle error is the motor's question, whose `Rs`
            // and `ψf` the estimates stand for: told wrong values would open it where it is blind.
            let along = coupled_walk(s, (x[RS], x[PSI_F]));
            let sine = if self.coupling.separable { COUPLING_OFF } else { COUPLING_ON };
            let sine2 = coupling_sine(x[2], i_d, i_q, x[PSI_F], self.saliency, along);
            self.coupling.follow(sine2 >= T::of(sine * sine), dt);
        }
        Gate { rs, psi_f, coupled: rs && !psi_f && self.coupling.separable }
    }

    /// Takes the next Jacobian at the estimate again, holds `ψf` apart from `Rs` until the coupling is
    /// shown separable again, and forgets the walk a held `Rs` gathered: after a seed, a new motor or a
    /// fault the predictions made before no longer describe the state, nor the currents the operating
    /// point, and the variance kept or set there is the one to start from.
    fn forget_linearisation(&mut self) {
        self.ahead = None;
        self.model.linearisation = None;
        self.coupling = Coupling::none();
        self.gathered = T::zero();
    }

    /// Shrinks the variance of each parameter the gate `g` holds, and its correlations, over
    /// [`AdaptiveSettings::held_settling`] (`dt` s since the last sample), while the other adapts: a
    /// congruence by a positive diagonal matrix, which keeps the covariance positive definite. A held
    /// `ψf` that walks with `Rs` settles about the line of that walk instead (a congruence by a
    /// shear): its spread about `ψf = along·Rs` shrinks, the coupling the walk built stays.
    fn settle_held(&mut self, g: Gate, dt: T) -> Result<(), ekf::Error> {
        let time = self.settings.held_settling;
        // Nothing is learnt while both are held (a start that idles unloaded below the split): the
        // variance a start's transients need is kept for them.
        if time <= T::zero() || !(g.rs || g.psi_f) {
            return Ok(());
        }
        let scale = Float::exp(-dt / (T::of(2.0) * time));
        let p = self.filter.covariance();
        let floor = |nominal: T| {
            let f = T::of(HELD_FLOOR) * nominal;
            f * f
        };
        if g.coupled {
            // Without settling, the start's variance of `ψf` would let it wander along the line the
            // steady voltages cannot see for as long as anything pushes it; shrunk towards zero
            // instead, it would no longer follow `Rs` in the walk's ratio.
            let along = coupled_walk(&self.settings, self.nominal);
            let spread =
                p[(PSI_F, PSI_F)] - T::of(2.0) * along * p[(PSI_F, RS)] + along * along * p[(RS, RS)];
            let least = T::of(COUPLED_FLOOR) * self.nominal.1;
            if spread > least * least {
                self.filter.shear_covariance(PSI_F, RS, scale, (T::one() - scale) * along)?;
            }
            return Ok(());
        }
        let parameters = [(RS, !g.rs, self.nominal.0), (PSI_F, !g.psi_f, self.nominal.1)];
        let mut factors = SVector::<T, N>::repeat(T::one());
        let mut shrunk = false;
        for (i, held, nominal) in parameters {
            if held && p[(i, i)] > floor(nominal) {
                factors[i] = scale;
                shrunk = true;
            }
        }
        if shrunk {
            self.filter.scale_covariance(&factors)?;
        }
        Ok(())
    }

    /// Gathers the walk of `Rs` while the gate `g` holds it, and adds what it gathered to its variance,
    /// up to `p0_rs`, at the sample it adapts again (see *A walk gathered while held*).
    fn gather_held(&mut self, g: Gate) -> Result<(), ekf::Error> {
        if !g.rs {
            self.gathered += self.settings.q_rs_held;
            return Ok(());
        }
        if self.gate.rs || self.gathered <= T::zero() {
            return Ok(());
        }
        let room = Float::max(self.settings.p0_rs - self.filter.covariance()[(RS, RS)], T::zero());
        let added = Float::min(self.gathered, room);
        self.gathered = T::zero();
        self.filter.add_variance(RS, added)
    }

    /// Takes the sample again, from the estimate, covariance and rejection count `before` it, with the
    /// uncertainty of a jump of the load, when the jump explains the sample's `innovation` by more than
    /// its evidence (see *A load that jumps*); returns the innovation the filter took. It does not
    /// fail: a jump the filter cannot take (a widened covariance it refuses) leaves the sample as it was
    /// taken. Out of line: it runs on a few samples in a hundred, and inlined it would take the
    /// filter's step out of line on every sample.
    #[cold]
    #[inline(never)]
    fn take_jump(
        &mut self,
        jump: LoadJump<T>,
        before: &(SVector<T, N>, SMatrix<T, N, N>, u16),
        input: &EstimatorInput<T>,
        innovation: Innovation<T, 2>,
    ) -> Innovation<T, 2> {
        // Without the voltages there was no prediction to miss a jump.
        let Some(v) = input.v_ab else {
            return innovation;
        };
        let Some(s_inv) = innovation.covariance.try_inverse() else {
            return innovation;
        };
        let (x, p, rejected) = before;
        let u = SVector::<T, 2>::new(v.alpha, v.beta);
        let f = self.model.process_jacobian(x, &u, input.dt);
        // A jump one sample before the last: the load, and the speed it has changed over that sample,
        // which the currents show first at this one (they do not see the load itself within a sample).
        let mut g = SVector::<T, N>::zeros();
        g[TL] = T::one();
        g[2] = f[(2, TL)];
        let h = f.fixed_rows::<2>(0) * g;
        let variance = jump.torque * jump.torque;
        let a = (h.transpose() * s_inv * innovation.residual)[0];
        let b = (h.transpose() * s_inv * h)[0];
        // A jump the innovation asks to be many times the largest a load takes is the model's error
        // (the dead time's at low speed, the iron's at the current limit), not the load's.
        let plausible = Float::abs(a) <= T::of(JUMP_SPAN) * jump.torque * b;
        if !(plausible && jump_evidence(a, b, variance) > jump.evidence) {
            return innovation;
        }
        // The sample as the filter took it, to stand if the jump cannot be taken.
        let taken = (*self.filter.state(), *self.filter.covariance(), self.rejected);
        self.rejected = *rejected;
        let again = self
            .filter
            .reset(*x, p + g * g.transpose() * variance)
            .map_err(EkfEstimatorError::from)
            .and_then(|()| {
                estimator::filter_sample(
                    &mut self.filter,
                    &self.model,
                    input,
                    &self.tuning,
                    &mut self.rejected,
                )
            });
        match again {
            Ok(innovation) => {
                self.jumps = self.jumps.saturating_add(1);
                innovation
            }
            // A jump the filter cannot take is not taken: the sample stands as it was (the covariance
            // it took, positive definite, passes the reset's checks again).
            Err(_) => {
                let _ = self.filter.reset(taken.0, taken.1);
                self.rejected = taken.2;
                innovation
            }
        }
    }

    /// Keeps the parameter estimates within their bounds (a state the filter drove beyond them, far
    /// from any motor, is put back on the bound with its covariance unchanged).
    fn bound(&mut self) -> Result<(), ekf::Error> {
        let (lo, hi) = self.settings.bounds;
        let x = *self.filter.state();
        let clamp = |v: T, n: T| Float::min(Float::max(v, lo * n), hi * n);
        let (rs, psi) = (clamp(x[RS], self.nominal.0), clamp(x[PSI_F], self.nominal.1));
        if rs != x[RS] || psi != x[PSI_F] {
            let mut y = x;
            y[RS] = rs;
            y[PSI_F] = psi;
            self.filter.set_state(y)?;
        }
        Ok(())
    }
}

impl<T: Scalar> Estimator<T> for AdaptiveEstimator<T> {
    type Error = EkfEstimatorError;

    /// Seeds the currents, speed and angle as [`EkfEstimator`](crate::EkfEstimator) does, and the load
    /// at zero with its initial variance; the parameter estimates and their variances are kept.
    fn seed(&mut self, seed: Seed<T>) -> Result<(), Self::Error> {
        let sigma = estimator::seed_sigma(seed.sigma, self.tuning.min_seed_sigma);
        let (rs, psi) = self.parameters();
        let p = self.filter.covariance();
        let kept = (p[(RS, RS)], p[(PSI_F, PSI_F)]);
        let angle = pmsm_model::frames::wrap_2pi(seed.angle);
        let zero = T::zero();
        let x0 = SVector::<T, N>::from([zero, zero, seed.omega, angle, zero, rs, psi]);
        let settings = &self.settings;
        let p0 = |t: &EkfTuning<T>| Self::covariance(t, settings, sigma, seed.speed_sigma, kept);
        estimator::reset_to_seed(&mut self.filter, &self.model, x0, &self.tuning, p0, seed.currents)?;
        self.nis = None;
        self.forget_linearisation();
        self.at_seed = [rs, psi, kept.0, kept.1];
        Ok(())
    }

    fn update(&mut self, input: &EstimatorInput<T>) -> Result<Estimate<T>, Self::Error> {
        let x = *self.filter.state();
        let gate = self.gate_at(&x, input.dt);
        self.gather_held(gate)?;
        if gate != self.gate {
            self.filter.set_process_noise(Self::process_noise(
                &self.tuning,
                &self.settings,
                self.nominal,
                gate,
            ))?;
            self.gate = gate;
        }
        self.settle_held(gate, input.dt)?;
        if input.v_ab.is_some() {
            self.model.schedule(self.filter.state());
        }
        // The predictions of the state at this sample from the last estimate and from the last one's
        // prediction: the next sample's `ahead` and linearisation point (see *What the noise does*).
        let ahead = self.settings.linearisation == ParameterLinearisation::TwoSamplesAhead;
        let predicted = input.v_ab.filter(|_| ahead).map(|v| {
            let u = SVector::<T, 2>::new(v.alpha, v.beta);
            let two = self.ahead.map(|a| self.model.advance(&a, &u, input.dt));
            (self.model.advance(self.filter.state(), &u, input.dt), two)
        });
        // The filter as it was, where the sample may have to be taken again with a jump of the load.
        // (`x`, taken before the gate, is still the state: the gate and the settling touch only `P`.)
        let current = x[0] * x[0] + x[1] * x[1];
        let jump = self
            .settings
            .load_jump
            .filter(|j| Float::abs(x[2]) < j.below_speed && current < j.below_current * j.below_current);
        let before = jump.map(|_| (*self.filter.state(), *self.filter.covariance(), self.rejected));
        let mut innovation =
            estimator::filter_sample(&mut self.filter, &self.model, input, &self.tuning, &mut self.rejected)?;
        // A rejected sample is a glitch's; below the least NIS no jump can have the evidence.
        if let (Some(jump), Some(before)) = (jump, before)
            && self.rejected == 0
            && innovation.nis > self.jump_nis
        {
            innovation = self.take_jump(jump, &before, input, innovation);
        }
        (self.ahead, self.model.linearisation) = match predicted {
            Some((one, two)) => (Some(one), two),
            None => (None, None),
        };
        self.bound()?;
        self.nis = Some(innovation.nis);
        Ok(self.estimate())
    }

    fn estimate(&self) -> Estimate<T> {
        let x = self.filter.state();
        Estimate { theta: x[3], omega: x[2], nis: self.nis }
    }

    /// A commissioned motor: its `Rs` and `ψf` become the nameplate the estimates start from again, and
    /// its `J` and `B` the equation of motion's.
    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), Self::Error> {
        let model = AdaptiveModel::of(motor, &self.tuning)
            .map_err(|e| EkfEstimatorError::Motor(e.within("model")))?;
        let mut x = *self.filter.state();
        x[RS] = motor.rs();
        x[PSI_F] = motor.psi_f();
        let p = *self.filter.covariance();
        self.filter.reset(x, p)?;
        self.model = model;
        self.nominal = (motor.rs(), motor.psi_f());
        let q = Self::process_noise(&self.tuning, &self.settings, self.nominal, self.gate);
        self.filter.set_process_noise(q)?;
        self.at_seed[0] = motor.rs();
        self.at_seed[1] = motor.psi_f();
        self.weakening_current = weakening_current(motor);
        self.saliency = motor.lq() - motor.ld();
        self.forget_linearisation();
        Ok(())
    }

    /// The estimates `(Rs, ψf)`, as [`AdaptiveEstimator::parameters`].
    fn learned_parameters(&self) -> Option<(T, T)> {
        Some(self.parameters())
    }

    /// [`AdaptiveEstimator::load_jumps`], or `None` with no jump to test for.
    fn load_jumps(&self) -> Option<u32> {
        self.settings.load_jump.map(|_| self.jumps)
    }

    /// Takes `Rs` and `ψf` back to their values and variances at the last seed. A run that ends in a
    /// fault may have learned the fault: seeded 180° off, the magnet flux read half the motor's, and
    /// every restart then began from it and diverged again.
    fn faulted(&mut self) {
        let [rs, psi, var_rs, var_psi] = self.at_seed;
        let mut x = *self.filter.state();
        let mut p = *self.filter.covariance();
        x[RS] = rs;
        x[PSI_F] = psi;
        for (i, var) in [(RS, var_rs), (PSI_F, var_psi)] {
            for j in 0..N {
                p[(i, j)] = T::zero();
                p[(j, i)] = T::zero();
            }
            p[(i, i)] = var;
        }
        // A covariance the filter accepted, with two rows and columns replaced by positive variances
        // that couple nothing: still positive definite, and the reset cannot fail.
        let _ = self.filter.reset(x, p);
        self.forget_linearisation();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_model::frames::AlphaBeta;

    fn model(d: crate::Discretisation) -> AdaptiveModel<f64> {
        let motor = MotorParams::chbeb2009();
        AdaptiveModel {
            nominal: PmsmModel::new(&motor, d).unwrap(),
            mechanics: Mechanics::of(&motor),
            linearisation: None,
        }
    }

    /// The Jacobian as the filter reads it (through the declared structure) against the `ekf` crate's
    /// central differences of the 7-state map, from standstill to 4000 rpm, with and without load, for
    /// every discretisation.
    #[test]
    fn the_jacobian_is_the_derivative_of_the_map() {
        use crate::Discretisation::{Exact, ForwardEuler, Rk4};
        for d in [Exact, Rk4 { substeps: 2 }, ForwardEuler] {
            let m = model(d);
            for (w, theta) in [(0.0, 0.3), (523.6, 2.0), (-1047.0, 6.1), (2094.4, 4.0), (-2094.4, 1.0)] {
                for (tl, rs, psi_f) in [(0.0, 1.7, 0.058), (3.3, 0.8, 0.12), (-2.0, 2.8, 0.031)] {
                    let x = SVector::<f64, N>::from([-1.0, 6.0, w, theta, tl, rs, psi_f]);
                    let u = SVector::<f64, 2>::new(40.0, -120.0);
                    let c = ekf::check_process_jacobian(&m, &x, &u, 500e-6);
                    assert!(c.max_rel_error < 1e-7, "{d:?}, {w} rad/s, Rs {rs}, ψf {psi_f}: {c:?}");
                }
            }
        }
    }

    /// The model through the filter against its naive twin: the same map with the `ekf` crate's
    /// central-difference Jacobian and no declared structure (the general path), on measurements of a
    /// motor whose `Rs` and `ψf` are 30 % and 10 % off the nameplate, with both parameters adapting.
    #[test]
    fn the_filter_follows_its_central_difference_twin() {
        struct Twin(AdaptiveModel<f64>);
        impl ProcessModel<f64, N, 2> for Twin {
            fn predict(&self, x: &SVector<f64, N>, u: &SVector<f64, 2>, dt: f64) -> SVector<f64, N> {
                self.0.predict(x, u, dt)
            }
        }
        impl MeasurementModel<f64, N, 2> for Twin {
            fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, 2> {
                self.0.measure(x)
            }
        }
        let p = MotorParams::<f64>::chbeb2009();
        let m = model(crate::Discretisation::Exact);
        let twin = Twin(m.clone());
        let diagonal = |d: [f64; N]| SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from(d));
        let q = diagonal([4e-4, 4e-4, 0.4, 1e-6, 0.03, 1e-5, 1e-8]);
        let p0 = diagonal([1e-2, 1e-2, 1.0, 1e-4, 10.0, 0.25, 1e-4]);
        let r = SMatrix::<f64, 2, 2>::from_diagonal_element(2.7e-4);
        let x0 = SVector::<f64, N>::from([0.0, 0.0, 1000.0, 0.5, 0.0, p.rs(), p.psi_f()]);
        let mut fast = Ekf::new(x0, p0, q, r).unwrap().with_pattern_check(false);
        let mut naive = fast;
        // A motor whose parameters are off, driving a load of 1 N m (it slows down).
        let mut truth = SVector::<f64, N>::from([0.0, 0.0, 1000.0, 0.5, 1.0, 1.3 * p.rs(), 0.9 * p.psi_f()]);
        let mut rng = pmsm_model::rng::SplitMix64::new(7);
        for k in 0..400 {
            let phase = 1000.0 * 500e-6 * f64::from(k) + 0.5 + 1.2;
            let u = SVector::<f64, 2>::new(-60.0 * phase.sin(), 60.0 * phase.cos());
            truth = m.predict(&truth, &u, 500e-6);
            let z = SVector::<f64, 2>::new(truth[0], truth[1])
                + SVector::<f64, 2>::new(rng.gaussian::<f64>(), rng.gaussian::<f64>()) * 0.016;
            fast.step(&m, &u, 500e-6, &m, &z).unwrap();
            naive.step(&twin, &u, 500e-6, &twin, &z).unwrap();
        }
        let (x, y) = (fast.state(), naive.state());
        for i in 0..N {
            assert!(
                (x[i] - y[i]).abs() <= 1e-8 * x[i].abs().max(1.0),
                "state {i}: {} against {}",
                x[i],
                y[i]
            );
        }
        let (pf, pn) = (fast.covariance(), naive.covariance());
        assert!((pf - pn).amax() <= 1e-8 * pn.amax(), "{pf} against {pn}");
        // The resistance and the load were learnt (the motor's are 1.82 Ω and 1 N m): the filters did
        // work.
        assert!(x[RS] > 1.05 * p.rs(), "Rs {}", x[RS]);
        assert!((x[TL] - 1.0).abs() < 0.5, "TL {}", x[TL]);
    }

    #[test]
    fn fitted_to_the_built_in_motor_is_the_documented_settings() {
        let s = AdaptiveSettings::<f64>::chbeb2009();
        assert!((s.p0_rs - 0.25).abs() < 1e-12 && (s.p0_psi_f - 1e-4).abs() < 1e-12);
        assert!((s.split_speed - 628.3185307179587).abs() < 1e-9 && (s.min_current - 1.0).abs() < 1e-12);
        assert!(s.validate().is_ok());
        let bad = AdaptiveSettings { bounds: (1.2, 2.0), ..s };
        assert_eq!(bad.validate().unwrap_err().field, "bounds.low");
        let fitted = (s.linearisation, s.thermal_ratio, s.held_settling);
        assert_eq!(fitted, (ParameterLinearisation::TwoSamplesAhead, -0.25, 2.0));
        // The walk of a held `Rs` is four times the one it takes while it adapts (in σ); the textbook
        // form walks the larger one and gathers none.
        assert!((s.q_rs_held / s.q_rs - 16.0).abs() < 1e-12 && s.q_rs_held > 0.0);
        let bad = AdaptiveSettings { q_rs_held: -1.0, ..s };
        assert_eq!(bad.validate().unwrap_err().field, "q_rs_held");
        assert_eq!(ParameterLinearisation::default(), ParameterLinearisation::TwoSamplesAhead);
        for ratio in [0.1, -1.5, f64::NAN] {
            let bad = AdaptiveSettings { thermal_ratio: ratio, ..s };
            assert_eq!(bad.validate().unwrap_err().field, "thermal_ratio", "{ratio}");
        }
    }

    /// The prediction without the Jacobian is the one with it; with a linearisation point set, the
    /// Jacobian is the map's derivative at the state for every column but those of `Rs` and `ψf`, which
    /// are the derivative at the point (checked against central differences at each).
    #[test]
    fn the_parameters_columns_are_taken_at_the_linearisation_point() {
        let mut m = model(crate::Discretisation::Exact);
        let u = SVector::<f64, 2>::new(40.0, -120.0);
        let x = SVector::<f64, N>::from([-1.0, 6.0, 523.6, 2.0, 3.3, 1.7, 0.058]);
        let at = SVector::<f64, N>::from([-1.2, 5.7, 530.0, 2.3, 3.0, 1.6, 0.060]);
        let (y, jac) = m.predict_with_jacobian(&x, &u, 500e-6);
        assert_eq!(m.advance(&x, &u, 500e-6), y);
        m.linearisation = Some(at);
        let (y_at, mixed) = m.predict_with_jacobian(&x, &u, 500e-6);
        assert_eq!(y_at, y);
        let there = ekf::numerical_process_jacobian(&model(crate::Discretisation::Exact), &at, &u, 500e-6);
        let here = ekf::numerical_process_jacobian(&model(crate::Discretisation::Exact), &x, &u, 500e-6);
        for r in 0..N {
            for c in 0..N {
                let want = if c == RS || c == PSI_F { there[(r, c)] } else { here[(r, c)] };
                assert!((mixed[(r, c)] - want).abs() <= 1e-6 * want.abs().max(1e-3), "({r}, {c})");
            }
        }
        // The two points are far enough apart that the columns differ.
        assert!((mixed[(0, RS)] - jac[(0, RS)]).abs() > 1e-3 * jac[(0, RS)].abs());
    }

    /// [`coupling_sine`] against finite differences of the steady dq voltages seen from a frame `δ`
    /// off while the drive holds the currents in it: on the 2.2 kW preset of `data/` at 750 rpm under
    /// rated load (MTPA) and on the built-in motor at 800 rpm and 2000 rpm (`id` = 0).
    #[test]
    fn the_coupling_sine_is_that_of_the_steady_voltages() {
        let rotate = |(x, y): (f64, f64), a: f64| (a.cos() * x - a.sin() * y, a.sin() * x + a.cos() * y);
        // (Rs, ψf, Ld, Lq, ω electrical, (id, iq)), the sine expected (to three digits)
        let cases = [
            ((2.2, 0.344_444, 0.027, 0.060, 235.619, (-3.458, 6.894)), 0.132),
            ((1.4, 0.061_467, 0.005_47, 0.007_58, 418.879, (0.0, 7.158)), -0.971),
            ((1.4, 0.061_467, 0.005_47, 0.007_58, 1047.198, (0.0, 7.158)), 0.971),
        ];
        for ((rs, psi, ld, lq, w, i), expected) in cases {
            let volts =
                |r: f64, p: f64, (id, iq): (f64, f64)| (r * id - w * lq * iq, r * iq + w * (ld * id + p));
            // What the estimator's model misses: the motor's voltages seen from its frame, minus its own.
            let residual = |d: f64, r: f64, p: f64| {
                let v = rotate(volts(rs, psi, rotate(i, d)), -d);
                let m = volts(r, p, i);
                (v.0 - m.0, v.1 - m.1)
            };
            let h = 1e-6;
            let diff = |f: &dyn Fn(f64) -> (f64, f64)| {
                let (a, b) = (f(h), f(-h));
                ((a.0 - b.0) / (2.0 * h), (a.1 - b.1) / (2.0 * h))
            };
            let along = -0.25 * psi / rs;
            let a = diff(&|e| residual(e, rs, psi));
            let c = diff(&|e| residual(0.0, rs + e, psi + along * e));
            let sine = (a.0 * c.1 - a.1 * c.0) / (a.0.hypot(a.1) * c.0.hypot(c.1));
            assert!((sine - expected).abs() < 5e-4, "{sine} against {expected}");
            let closed = coupling_sine(w, i.0, i.1, psi, lq - ld, along);
            assert!((closed - sine * sine).abs() < 1e-6, "{closed} against {}", sine * sine);
        }
        assert_eq!(coupling_sine(0.0, 0.0, 5.0, 0.06, 0.002, -0.01), 1.0);
    }

    /// With `held_settling`, while the other parameter adapts, a held parameter's variance falls by
    /// `exp(−dt/τ)` per sample and its correlation coefficients stay; the adapting one's is left alone,
    /// and while both are held (no current, no speed: nothing measured of either) nothing settles.
    #[test]
    fn a_held_parameter_s_variance_settles_and_keeps_its_correlations() {
        let (m, t) = (MotorParams::<f64>::chbeb2009(), EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0));
        let s = AdaptiveSettings::<f64>::chbeb2009();
        assert_eq!(s.held_settling, 2.0);
        let mut e = AdaptiveEstimator::new(&m, t, s).unwrap();
        let dt = 500e-6;
        let idle =
            EstimatorInput { i_ab: AlphaBeta::new(0.0, 0.0), v_ab: Some(AlphaBeta::new(0.0, 0.0)), dt };
        e.update(&idle).unwrap();
        let start = *e.filter().covariance();
        for _ in 0..100 {
            e.update(&idle).unwrap();
        }
        assert_eq!(e.adapting(), (false, false));
        for i in [RS, PSI_F] {
            assert!((e.filter().covariance()[(i, i)] / start[(i, i)] - 1.0).abs() < 1e-12, "{i}");
        }
        // Where `Rs` adapts and `ψf` is held, on a covariance that correlates them.
        let mut p = start;
        p[(RS, PSI_F)] = 0.5 * (p[(RS, RS)] * p[(PSI_F, PSI_F)]).sqrt();
        p[(PSI_F, RS)] = p[(RS, PSI_F)];
        p[(PSI_F, 0)] = 0.3 * (p[(0, 0)] * p[(PSI_F, PSI_F)]).sqrt();
        p[(0, PSI_F)] = p[(PSI_F, 0)];
        e.filter.reset(*e.filter().state(), p).unwrap();
        let rs_adapts = Gate { rs: true, psi_f: false, coupled: false };
        for _ in 0..100 {
            e.settle_held(rs_adapts, dt).unwrap();
        }
        let after = e.filter().covariance();
        let expected = (-100.0 * dt / s.held_settling).exp();
        let ratio = |i: usize| after[(i, i)] / p[(i, i)];
        assert!((ratio(PSI_F) / expected - 1.0).abs() < 1e-9, "{} against {expected}", ratio(PSI_F));
        assert!((ratio(RS) - 1.0).abs() < 1e-12 && (ratio(0) - 1.0).abs() < 1e-12);
        let correlation =
            |p: &SMatrix<f64, N, N>, i: usize| p[(i, PSI_F)] / (p[(i, i)] * p[(PSI_F, PSI_F)]).sqrt();
        for i in [RS, 0] {
            assert!((correlation(after, i) - correlation(&p, i)).abs() < 1e-12, "{i}");
        }
        // Coupled, `ψf` walks with `Rs` but has no walk of its own: its spread about the walk's line
        // `ψf = along·Rs` settles, and everything that does not involve `ψf` stays.
        let before = *e.filter().covariance();
        e.settle_held(Gate { coupled: true, ..rs_adapts }, dt).unwrap();
        let after = e.filter().covariance();
        let along = coupled_walk(&s, (m.rs(), m.psi_f()));
        let spread = |p: &SMatrix<f64, N, N>| {
            p[(PSI_F, PSI_F)] - 2.0 * along * p[(PSI_F, RS)] + along * along * p[(RS, RS)]
        };
        let ratio = spread(after) / spread(&before);
        assert!((ratio / (-dt / s.held_settling).exp() - 1.0).abs() < 1e-9, "{ratio}");
        for i in (0..N).filter(|&i| i != PSI_F) {
            for j in (0..N).filter(|&j| j != PSI_F) {
                assert_eq!(after[(i, j)], before[(i, j)]);
            }
            // The covariance of `ψf − along·Rs` with every other state shrinks by the same σ factor.
            let with = |p: &SMatrix<f64, N, N>| p[(PSI_F, i)] - along * p[(RS, i)];
            if i != RS && with(&before).abs() > 0.0 {
                assert!((with(after) / with(&before) / ratio.sqrt() - 1.0).abs() < 1e-9, "{i}");
            }
        }
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let b = AdaptiveSettings { held_settling: bad, ..s };
            assert_eq!(b.validate().unwrap_err().field, "held_settling", "{bad}");
        }
    }

    /// While held, `Rs` gathers its held walk without moving or correlating with anything; the sample
    /// it adapts again, its variance takes what was gathered, up to `p0_rs`, and only it.
    #[test]
    fn a_held_resistance_gathers_its_walk_and_takes_it_when_it_adapts_again() {
        let (m, t) = (MotorParams::<f64>::chbeb2009(), EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0));
        let s = AdaptiveSettings::<f64>::chbeb2009();
        let mut e = AdaptiveEstimator::new(&m, t, s).unwrap();
        let held = Gate { rs: false, psi_f: true, coupled: false };
        let adapts = Gate { rs: true, psi_f: false, coupled: false };
        // A settled `Rs` (1 % σ) that was held for 1000 samples.
        let mut p = *e.filter().covariance();
        p[(RS, RS)] = (0.01 * m.rs()).powi(2);
        e.filter.reset(*e.filter().state(), p).unwrap();
        e.gate = held;
        for _ in 0..1000 {
            e.gather_held(held).unwrap();
        }
        assert_eq!(*e.filter().covariance(), p, "nothing moves while held");
        e.gather_held(adapts).unwrap();
        let after = *e.filter().covariance();
        assert!((after[(RS, RS)] - p[(RS, RS)] - 1000.0 * s.q_rs_held).abs() < 1e-12 * after[(RS, RS)]);
        let mut rest = after;
        rest[(RS, RS)] = p[(RS, RS)];
        assert_eq!(rest, p, "only the variance of Rs changes");
        // Once taken, nothing more: the gate already adapted.
        e.gate = adapts;
        e.gather_held(adapts).unwrap();
        assert_eq!(*e.filter().covariance(), after);
        // A long spell is capped at the initial variance.
        e.gate = held;
        for _ in 0..1_000_000 {
            e.gather_held(held).unwrap();
        }
        e.gather_held(adapts).unwrap();
        assert!((e.filter().covariance()[(RS, RS)] / s.p0_rs - 1.0).abs() < 1e-12);
        // A seed forgets what was gathered.
        e.gate = held;
        e.gather_held(held).unwrap();
        e.forget_linearisation();
        assert_eq!(e.gathered, 0.0);
    }

    /// Where `Rs` adapts and `ψf` is held, the walk of the two is one walk along `[1, ratio·ψf/Rs]`: a
    /// rank-one block whose `ψf` variance is the ratio's square of `Rs`'s in relative terms; with the
    /// ratio zero, or where `ψf` adapts, the block is diagonal.
    #[test]
    fn the_coupling_is_judged_at_the_estimated_parameters_not_the_told_ones() {
        // The 2.2 kW preset at 750 rpm under rated load (MTPA), told `Rs` ×1.3 and `ψf` ×0.95: at the
        // told values the sine is 0.76 and the walk would open, at the motor's it is 0.32.
        let (rs, psi) = (2.2, 0.344_444);
        let spec = pmsm_model::params::MotorSpec {
            pole_pairs: 3,
            rs: 1.3 * rs,
            ld: 0.027,
            lq: 0.060,
            psi_f: 0.95 * psi,
            inertia: 4.5e-3,
            friction: 2.0e-3,
            leakage: 0.0,
        };
        let told = MotorParams::new(spec).unwrap();
        let t = EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0);
        // The ratio as it was measured (−0.2; with the default −0.25 the sine at the told values is
        // 0.497, just below the gate's 0.5).
        let s =
            AdaptiveSettings { thermal_ratio: -0.2, ..AdaptiveSettings::fitted(&told, 3000.0, 16.0, 14.0) };
        let coupled_after_100_ms = |at: (f64, f64)| {
            let mut e = AdaptiveEstimator::new(&told, t, s).unwrap();
            // θ = 0, so that (iα, iβ) = (id, iq).
            let x = SVector::<f64, N>::from([-3.458, 6.894, 235.619, 0.0, 14.0, at.0, at.1]);
            (0..200).map(|_| e.gate_at(&x, 500e-6)).last().unwrap()
        };
        let motor = coupled_after_100_ms((rs, psi));
        assert!(motor.rs && !motor.psi_f && !motor.coupled, "{motor:?}");
        let at_told = coupled_after_100_ms((1.3 * rs, 0.95 * psi));
        assert!(at_told.coupled, "{at_told:?}");
    }

    #[test]
    fn a_held_magnet_walks_with_the_resistance_in_the_thermal_ratio() {
        let (m, t) = (MotorParams::<f64>::chbeb2009(), EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0));
        let s = AdaptiveSettings::<f64>::chbeb2009();
        let nominal = (m.rs(), m.psi_f());
        let q =
            AdaptiveEstimator::process_noise(&t, &s, nominal, Gate { rs: true, psi_f: false, coupled: true });
        let relative =
            |i: usize, j: usize| q[(i, j)] / ([m.rs(), m.psi_f()][i - RS] * [m.rs(), m.psi_f()][j - RS]);
        assert!((relative(PSI_F, PSI_F) / relative(RS, RS) - 0.0625).abs() < 1e-12);
        assert!((relative(RS, PSI_F) / relative(RS, RS) + 0.25).abs() < 1e-12);
        let det = q[(RS, RS)] * q[(PSI_F, PSI_F)] - q[(RS, PSI_F)] * q[(PSI_F, RS)];
        assert!(det.abs() <= 1e-12 * q[(RS, RS)] * q[(PSI_F, PSI_F)]);
        let none = AdaptiveSettings { thermal_ratio: 0.0, ..s };
        let held = AdaptiveEstimator::process_noise(
            &t,
            &none,
            nominal,
            Gate { rs: true, psi_f: false, coupled: true },
        );
        assert_eq!((held[(RS, PSI_F)], held[(PSI_F, PSI_F)]), (0.0, 0.0));
        let fast = AdaptiveEstimator::process_noise(
            &t,
            &s,
            nominal,
            Gate { rs: false, psi_f: true, coupled: false },
        );
        assert_eq!((fast[(RS, RS)], fast[(RS, PSI_F)], fast[(PSI_F, PSI_F)]), (0.0, 0.0, s.q_psi_f));
    }

    /// The evidence in closed form is the log of the ratio of the innovation's Gaussian likelihoods
    /// with the covariance widened by the jump and without, computed directly (inverses and
    /// determinants), on pseudo-random innovations, covariances and directions (a fixed seed).
    #[test]
    fn the_jump_s_evidence_is_the_log_likelihood_ratio() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..200 {
            let l = SMatrix::<f64, 2, 2>::new(1.0 + next().abs(), 0.0, next(), 0.1 + next().abs());
            let s = l * l.transpose();
            let (y, h) =
                (SVector::<f64, 2>::new(3.0 * next(), 3.0 * next()), SVector::<f64, 2>::new(next(), next()));
            let variance = 10f64.powf(2.0 * next());
            let s_inv = s.try_inverse().unwrap();
            let (a, b) = ((h.transpose() * s_inv * y)[0], (h.transpose() * s_inv * h)[0]);
            let widened = s + h * h.transpose() * variance;
            let nis = |c: &SMatrix<f64, 2, 2>| (y.transpose() * c.try_inverse().unwrap() * y)[0];
            let direct =
                0.5 * (nis(&s) - nis(&widened)) - 0.5 * (widened.determinant() / s.determinant()).ln();
            let closed = jump_evidence(a, b, variance);
            assert!((closed - direct).abs() < 1e-9 * (1.0 + direct.abs()), "{closed} against {direct}");
        }
    }

    /// Below [`LoadJump::least_nis`] no jump of any size along any direction reaches the evidence, and
    /// just above it one does: the bound that spares the test's Jacobian is exact, not a guess.
    #[test]
    fn below_the_least_nis_no_jump_has_the_evidence() {
        for evidence in [0.0, 0.5, 1.0, 3.0] {
            let jump = LoadJump { torque: 1.0, below_speed: 1.0, below_current: 1.0, evidence };
            let x = jump.least_nis();
            assert!((x - 1.0 - x.ln() - 2.0 * evidence).abs() < 1e-9, "{evidence}: {x}");
            assert!(x >= 1.0);
            // The best a jump can do for an innovation of NIS `nis`: all of it along `h` (a² = nis·b),
            // at the variance that maximises the evidence; a grid of variances around it.
            let best = |nis: f64| {
                (-60..=60)
                    .map(|k| jump_evidence(nis.sqrt(), 1.0, 10f64.powf(f64::from(k) / 10.0)))
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            assert!(best(x * (1.0 - 1e-6)) <= evidence + 1e-9, "{evidence}");
            assert!(best(x * 1.05) > evidence, "{evidence}");
        }
    }

    /// The fitted jump is the built-in motor's peak magnet torque, tested below the speed where the
    /// back-EMF equals the drop at the current limit; a commissioned nameplate scales both; the
    /// textbook form tests for none, and a bad jump is refused, named.
    #[test]
    fn the_load_jump_is_fitted_to_the_motor() {
        let motor = MotorParams::<f64>::chbeb2009();
        let s = AdaptiveSettings::<f64>::chbeb2009();
        let jump = s.load_jump.unwrap();
        assert!((jump.torque - 1.5 * 5.0 * motor.psi_f() * 15.0).abs() < 1e-12);
        assert!((jump.below_speed * motor.psi_f() - motor.rs() * 15.0).abs() < 1e-12);
        assert!((jump.below_current - 12.0).abs() < 1e-12);
        assert_eq!(jump.evidence, JUMP_EVIDENCE);
        assert!((jump.least_nis() - 4.505).abs() < 1e-3);
        let hot = MotorParams::new(pmsm_model::params::MotorSpec {
            rs: 1.5 * motor.rs(),
            psi_f: 0.9 * motor.psi_f(),
            ..motor.spec()
        })
        .unwrap();
        let refitted = s.refitted(&motor, &hot).load_jump.unwrap();
        let expected = LoadJump::fitted(&hot, 15.0);
        assert!((refitted.torque - expected.torque).abs() < 1e-12);
        assert!((refitted.below_speed - expected.below_speed).abs() < 1e-9);
        assert_eq!(s.at_estimate().load_jump, None);
        for (bad, field) in [
            (LoadJump { torque: 0.0, ..jump }, "load_jump.torque"),
            (LoadJump { below_speed: f64::NAN, ..jump }, "load_jump.below_speed"),
            (LoadJump { below_current: -1.0, ..jump }, "load_jump.below_current"),
            (LoadJump { evidence: -1.0, ..jump }, "load_jump.evidence"),
        ] {
            let e = AdaptiveSettings { load_jump: Some(bad), ..s }.validate().unwrap_err();
            assert_eq!(e.field, field);
        }
    }
}
