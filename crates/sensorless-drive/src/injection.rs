//! Saliency tracking by high-frequency injection: the rotor angle at zero and low speed, where the
//! back-EMF the EKF reads has faded.
//!
//! **Choice: square-wave injection on the estimated d axis at the sampling rate.** Each control
//! period the drive adds `±V` (alternating) to the d̂ voltage. Over a period the high-frequency model
//! is the incremental inductance alone (the resistive drop and the back-EMF change little in one
//! period), so with the estimation error `ε = θ̂ − θ` the current steps, in the estimated frame, by
//!
//! `Δî_d = Ts V (cos²ε / Ld + sin²ε / Lq)`, `Δî_q = Ts V sin 2ε (1/Lq − 1/Ld) / 2`:
//!
//! the q̂ step is the error signal. Alternating at the sampling rate puts the injection at the highest
//! frequency the samples can see (1 kHz at `Ts` = 500 µs), the farthest from the loops' bandwidths, and
//! needs no filter with a delay: the high-frequency part of the samples is `(Δi_k − Δi_{k−1})/2` with
//! the sign of the period's injection, the second difference removing the fundamental's slope, and the
//! current loop's own steps — the change of its q̂ voltage from one period to the next, `Ts δv_q / Lq` —
//! subtracted (unlike a slope, those steps follow the speed loop and would read as an angle error). The
//! loops get the mean of two consecutive samples, in which the alternating part cancels exactly. A
//! pulsating sinusoidal injection would need several samples per period, i.e. a lower frequency nearer
//! the current loop, and band-pass filters whose delay the observer then has to carry. Because it
//! reads inductances only, the signal does not depend on `Rs` or `ψf`.
//!
//! **Observer.** A tracking loop on `ε ≈ e/2`, `e = Δî_q / (Ts V (1/Lq − 1/Ld) / 2) ≈ sin 2ε`, with the
//! rotor's mechanics as a model: the acceleration the torque of the current reference gives
//! (`np (Te − B Ω) / J`, believed parameters) is fed forward, and a third state learns what it misses
//! (the load, a wrong ψf or J):
//! `θ̂ ← θ̂ + Ts (ω̂ − 3ωn ε)`, `ω̂ ← ω̂ + Ts (a_model + â − 3ωn² ε)`, `â ← â − Ts ωn³ ε` (a triple pole at
//! `−ωn`). Without the model a speed loop at its usual bandwidth would chase the observer's lag and ring.
//! It locks to the nearest saliency axis, so it keeps the polarity it is started with (the pulse
//! test's).
//!
//! **Load.** Saturation that couples the axes turns the incremental inductance's axes away from the
//! rotor's as the current grows, and the tracker locks on the turned axis:
//! [`InjectionSettings::axis_shift`] removes a shift proportional to `iq`, and
//! [`InjectionSettings::axis_shift_of`] fits it from a magnetic model of the motor at an operating point.
//! The observer tracks the turned axis, and the wave is injected along it (not along the returned,
//! compensated d̂ axis): there the q response vanishes whatever the inductances believed, so the lock
//! does not depend on the error signal's gain. Injected along the compensated axis, the loop would turn
//! the estimate back onto the saliency axis and undo the compensation.
//! The built-in motor's model saturates its d axis alone, which shifts nothing, so the preset's shift is
//! zero. On a cross-saturating plant (`pmsm_model::magnetics::CrossSaturating`, 5° at rated current)
//! `sensorless-sim`'s `tests/cross_saturation.rs` measures the shift at zero speed under rated load and
//! its removal (`docs/low-speed.md`).

use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::{check, non_negative, positive};
use pmsm_model::frames::{AlphaBeta, Dq, Rotation, wrap_2pi};
use pmsm_model::magnetics::MagneticModel;
use pmsm_model::params::MotorParams;

use crate::model::Scalar;

/// The built-in motor's wave (V) and the link it was fitted on (V).
const BUILT_IN_VOLTAGE: f64 = 60.0;
const BUILT_IN_LINK: f64 = 316.0;

/// Settings of the injection and of the hand-over to the EKF.
///
/// ```
/// use sensorless_drive::InjectionSettings;
/// let s = InjectionSettings::<f64>::chbeb2009();
/// assert!(s.validate(500e-6).is_ok());
/// let bad = InjectionSettings { on_below: 200.0, ..s };
/// assert_eq!(bad.validate(500e-6).unwrap_err().field, "off_above");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InjectionSettings<T> {
    /// Amplitude of the square wave on the estimated d axis (V).
    pub voltage: T,
    /// Electrical speed (rad/s) below which the estimate falling through hands back to the injection,
    /// once it has stayed there for `dwell`.
    pub on_below: T,
    /// How long the estimate must stay below `on_below` (s): a rotor that only passes through zero
    /// (a reversal at full torque) stays with the estimator.
    pub dwell: T,
    /// Electrical speed (rad/s, above `on_below`: the hysteresis) above which the injection hands over
    /// to the EKF and stops.
    pub off_above: T,
    /// Natural frequency of the tracking observer (rad/s).
    pub bandwidth: T,
    /// Natural frequency while the error is small (rad/s, at most `bandwidth`): the observer slows down
    /// in steady state, where the sensor noise, not the rotor, moves the error signal, and speeds up to
    /// `bandwidth` as the error's mean grows to `settle_error` (a load step).
    pub quiet_bandwidth: T,
    /// Mean angle error (rad) at which the observer runs at `bandwidth`.
    pub settle_error: T,
    /// Shift of the saliency axis per ampere of `iq` (rad/A), subtracted from the tracked angle.
    pub axis_shift: T,
}

impl<T: Scalar> InjectionSettings<T> {
    /// For the built-in motor at `Ts` = 500 µs: ±60 V (the d current steps by 5.5 A per period, about
    /// 3 A peak of ripple and 7.6 W of copper loss on the saturated d axis, measured; the error signal is
    /// 0.8 A at 45°, 40 times the sensor's 20 mA, and the 1 µs dead time's 1.6 V is 2.6 % of the wave —
    /// at 24 V the dead time left 6° of error at 50 rpm, at 60 V 2.9°), the EKF from 80 rad/s (153 rpm)
    /// up, back to the injection after 20 ms below 40 rad/s (76 rpm), an observer at 15 Hz that speeds
    /// up to 40 Hz as its error's mean grows to 1°, no axis shift (the simulated motor has none).
    pub fn chbeb2009() -> Self {
        Self {
            voltage: T::of(BUILT_IN_VOLTAGE),
            on_below: T::of(40.0),
            dwell: T::of(0.02),
            off_above: T::of(80.0),
            bandwidth: T::of(2.0 * core::f64::consts::PI * 40.0),
            quiet_bandwidth: T::of(2.0 * core::f64::consts::PI * 15.0),
            settle_error: T::of(1.0f64.to_radians()),
            axis_shift: T::zero(),
        }
    }

    /// [`chbeb2009`](Self::chbeb2009) on a link of `dc_voltage` (V): the wave takes the built-in
    /// motor's share of its link, 60 V of 316 V (a third of the voltage circle), so that a low-voltage
    /// drive keeps the same room for its loops; the other settings are the built-in ones.
    ///
    /// ```
    /// use sensorless_drive::InjectionSettings;
    /// let s = InjectionSettings::<f64>::for_link(48.0);
    /// assert!((s.voltage - 60.0 * 48.0 / 316.0).abs() < 1e-12);
    /// assert_eq!(InjectionSettings::<f64>::for_link(316.0), InjectionSettings::chbeb2009());
    /// ```
    pub fn for_link(dc_voltage: T) -> Self {
        Self { voltage: T::of(BUILT_IN_VOLTAGE) * (dc_voltage / T::of(BUILT_IN_LINK)), ..Self::chbeb2009() }
    }

    /// The [`axis_shift`](Self::axis_shift) of a motor whose flux–current map is `magnetics`, fitted at
    /// the rotor-frame current `at` (A; the rated operating point of the drive's current strategy): the
    /// saliency axis's turn there ([`MagneticModel::saliency_axis_shift`]) over its `iq` (rad/A).
    ///
    /// ```
    /// use pmsm_model::frames::Dq;
    /// use pmsm_model::magnetics::{CrossSaturating, SaturatingD};
    /// use sensorless_drive::InjectionSettings;
    /// let rated = Dq::new(-1.0, 7.2);
    /// let k = InjectionSettings::axis_shift_of(&CrossSaturating::<f64>::chbeb2009(), rated)?;
    /// assert!((k * rated.q).to_degrees() > 5.0); // 5° at (0, 7.158 A), more with id < 0
    /// assert_eq!(InjectionSettings::axis_shift_of(&SaturatingD::<f64>::chbeb2009(), rated)?, 0.0);
    /// let zero = InjectionSettings::axis_shift_of(&SaturatingD::<f64>::chbeb2009(), Dq::new(0.0, 0.0));
    /// assert_eq!(zero.unwrap_err().field, "iq");
    /// # Ok::<(), pmsm_model::FieldError>(())
    /// ```
    ///
    /// # Errors
    /// `id` not finite, `iq` not finite or zero (no load, no slope), or a model that gives no finite
    /// shift there (`axis_shift`).
    pub fn axis_shift_of<M: MagneticModel<T>>(magnetics: &M, at: Dq<T>) -> Result<T, FieldError> {
        check("id", at.d, |_| true, "finite")?;
        let iq = check("iq", at.q, |v| v != T::zero(), "finite and != 0")?;
        let shift = magnetics.saliency_axis_shift(magnetics.flux(at));
        check("axis_shift", shift / iq, |_| true, "finite")
    }

    /// Checks the settings against the sample time `ts`; the error names the field.
    ///
    /// # Errors
    /// A voltage, speed or bandwidth that is not finite and positive, `off_above` not above
    /// `on_below`, an observer too fast for the sample time (`bandwidth · ts` above 0.5), or an axis
    /// shift that is not finite.
    pub fn validate(&self, ts: T) -> Result<(), FieldError> {
        positive("voltage", self.voltage)?;
        non_negative("on_below", self.on_below)?;
        non_negative("dwell", self.dwell)?;
        check("off_above", self.off_above, |v| v > self.on_below, "above on_below")?;
        check("bandwidth", self.bandwidth, |v| v > T::zero() && v * ts <= T::of(0.5), "in (0, 0.5 / Ts]")?;
        check(
            "quiet_bandwidth",
            self.quiet_bandwidth,
            |v| v > T::zero() && v <= self.bandwidth,
            "in (0, bandwidth]",
        )?;
        positive("settle_error", self.settle_error)?;
        check("axis_shift", self.axis_shift, |_| true, "finite")?;
        Ok(())
    }
}

/// The injection and its tracking observer, one [`update`](Self::update) per control sample.
///
/// The injection is applied along the tracked saliency axis as the current controller modulates it: the
/// returned angle plus the axis shift, advanced by `advance` samples of the returned speed (the
/// controller's `angle_advance`, half a sample when the duties apply from the sampling instant);
/// [`injection`](Self::injection) gives it in the controller's frame. The tracker reads each period's
/// response in the frame of its own injection, so the rotor turning between samples does not bias it.
///
/// ```
/// use pmsm_model::frames::AlphaBeta;
/// use pmsm_model::params::MotorParams;
/// use sensorless_drive::{InjectionSettings, SaliencyTracker};
/// let motor = MotorParams::<f64>::chbeb2009();
/// let mut t = SaliencyTracker::new(InjectionSettings::chbeb2009(), &motor, 0.5, 1.0, 0.0);
/// assert_eq!(t.injection().d.abs(), 60.0); // the voltage to add over the coming sample
/// let (theta, omega) = t.update(AlphaBeta::new(0.0, 0.0), 500e-6, Default::default());
/// assert_eq!((theta, omega), (1.0, 0.0)); // no history yet: nothing to correct
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaliencyTracker<T> {
    settings: InjectionSettings<T>,
    /// `(1/Lq − 1/Ld) / 2`: the error signal per volt-second.
    saliency: T,
    /// The controller's angle advance (samples).
    advance: T,
    theta: T,
    omega: T,
    /// Sign of the injection over the coming sample, and the angle of its frame.
    sign: T,
    frame: T,
    /// The axis shift subtracted from the tracked angle for the coming sample (rad): the angle of the
    /// injection's frame in the controller's.
    shift: T,
    /// The last sample's current, and the q̂ part of the change into it, in the frame of the injection
    /// that caused it.
    last: Option<AlphaBeta<T>>,
    last_q: Option<T>,
    /// `1 / Lq` (1/H).
    inv_lq: T,
    /// The controller's q̂ voltage (without the injection) over the coming period, and over the period
    /// that just ended (V).
    next_vq: Option<T>,
    last_vq: Option<T>,
    /// The mechanics: `1.5 np` (torque per A·Wb), `ψf`, `Ld − Lq`, `np / J`, `B / np` (the friction on
    /// the electrical speed).
    torque_per_flux: T,
    psi_f: T,
    ld_minus_lq: T,
    np_over_j: T,
    friction: T,
    /// The acceleration the model misses (electrical rad/s²).
    missing: T,
    /// The last error signal `e ≈ sin 2ε` (for telemetry), and the angle error's mean (rad, over a few
    /// milliseconds) that sets the bandwidth.
    signal: T,
    mean_error: T,
}

impl<T: Scalar> SaliencyTracker<T> {
    /// A tracker started at angle `theta` and speed `omega` (electrical) for the motor `motor` believed by
    /// the drive (its inductances scale the error signal; their errors change the loop gain, not where it
    /// locks), with the current controller's angle advance `advance` (samples).
    pub fn new(
        settings: InjectionSettings<T>,
        motor: &MotorParams<T>,
        advance: T,
        theta: T,
        omega: T,
    ) -> Self {
        let half = T::of(0.5);
        Self {
            settings,
            saliency: half * (T::one() / motor.lq() - T::one() / motor.ld()),
            advance,
            theta: wrap_2pi(theta),
            omega,
            sign: T::one(),
            frame: theta,
            shift: T::zero(),
            last: None,
            last_q: None,
            inv_lq: T::one() / motor.lq(),
            next_vq: None,
            last_vq: None,
            torque_per_flux: T::of(1.5) * motor.np(),
            psi_f: motor.psi_f(),
            ld_minus_lq: motor.ld() - motor.lq(),
            np_over_j: motor.np() / motor.inertia(),
            friction: motor.friction() / motor.np(),
            missing: T::zero(),
            signal: T::zero(),
            // Fast until the first errors have been seen.
            mean_error: settings.settle_error,
        }
    }

    /// Tells the tracker the controller's rotor-frame voltage over the coming period, the injection not
    /// included (V): its change from one period to the next is removed from the error signal.
    pub fn applied(&mut self, v_dq: Dq<T>) {
        // Its q part in the injection's frame, where the error signal is read.
        let (sin, cos) = Float::sin_cos(self.shift);
        self.next_vq = Some(v_dq.q * cos - v_dq.d * sin);
    }

    /// The voltage to add over the coming sample (V, in the controller's rotor frame: along its d axis
    /// turned by the axis shift).
    pub fn injection(&self) -> Dq<T> {
        let (sin, cos) = Float::sin_cos(self.shift);
        let v = self.sign * self.settings.voltage;
        Dq::new(v * cos, v * sin)
    }

    /// The current the loops should see: the mean of this sample's and the last, in which the
    /// alternating response cancels.
    pub fn fundamental(&self, i_ab: AlphaBeta<T>) -> AlphaBeta<T> {
        match self.last {
            Some(last) => (i_ab + last) * T::of(0.5),
            None => i_ab,
        }
    }

    /// The last error signal `≈ sin 2ε` (dimensionless).
    pub fn signal(&self) -> T {
        self.signal
    }

    /// One sample: the measured current `i_ab` at its end, the period `dt` just held (s) and the
    /// current reference the loops held over it (A: its torque drives the model, its `iq` the axis
    /// shift). Returns the angle and speed for this sample, and sets up the injection of the next
    /// period.
    pub fn update(&mut self, i_ab: AlphaBeta<T>, dt: T, i_ref: Dq<T>) -> (T, T) {
        // `sign` and `frame` are still those of the period that just ended.
        let q = self.last.map(|last| Rotation::new(self.frame).park(i_ab - last).q);
        let (vq, vq_before) = (self.next_vq.take(), self.last_vq);
        let mut error = T::zero();
        if let (Some(q), Some(before)) = (q, self.last_q) {
            // The second difference removes the fundamental's slope, the controller's step its own
            // response; the sign, the alternation.
            let step = match (vq, vq_before) {
                (Some(v), Some(b)) => dt * (v - b) * self.inv_lq,
                _ => T::zero(),
            };
            let hf_q = (q - before - step) * (self.sign * T::of(0.5));
            let gain = dt * self.settings.voltage * self.saliency;
            // `e ≈ sin 2ε`; clipped so that a bad sample cannot throw the loop by more than 45°.
            let e = Float::max(Float::min(hf_q / gain, T::one()), -T::one());
            self.signal = e;
            // The error of the period's mid-point, i.e. of the last sample's estimate.
            error = e * T::of(0.5);
        }
        // The mean over 5 ms: long enough to average the noise, short against a load step's 20 ms.
        let k = Float::min(dt / T::of(5e-3), T::one());
        self.mean_error = self.mean_error + k * (error - self.mean_error);
        let busy = Float::min(Float::abs(self.mean_error) / self.settings.settle_error, T::one());
        let (fast, quiet) = (self.settings.bandwidth, self.settings.quiet_bandwidth);
        let wn = quiet + (fast - quiet) * busy;
        let three = T::of(3.0);
        let torque = self.torque_per_flux * i_ref.q * (self.psi_f + self.ld_minus_lq * i_ref.d);
        let model = self.np_over_j * torque - self.friction * self.omega;
        self.theta = wrap_2pi(self.theta + dt * (self.omega - three * wn * error));
        self.omega += dt * (model + self.missing - three * wn * wn * error);
        self.missing -= dt * wn * wn * wn * error;
        self.last = Some(i_ab);
        self.last_q = q;
        self.last_vq = vq;
        self.shift = self.settings.axis_shift * i_ref.q;
        let theta = wrap_2pi(self.theta - self.shift);
        self.sign = -self.sign;
        self.frame = self.theta + self.advance * dt * self.omega;
        (theta, self.omega)
    }
}
