//! The stator resistance and the inverter's voltage error from a staircase of d currents at standstill.
//!
//! Why: the dead time (and any device drop) makes the inverter apply less than the command, by an amount
//! that follows the sign of each phase current. At standstill that error is of the order of the resistive
//! drop itself (1 µs at 5 kHz on 316 V is 1.6 V per leg against `Rs·I` = 2.8 V at 2 A on the built-in
//! motor), so an uncompensated two-level measurement mistakes it for resistance, and the EKF and the
//! dead-time compensation both need it.
//!
//! How: the current loop, at the detected d-axis angle and zero speed, holds the d currents
//! `LEVELS × I` (with no q current but what damps the rotor's swing, see below), positive and negative in turn, with the dead-time compensation off. After
//! each level has settled, the commanded d voltage and the measured d current are averaged. The level
//! means from half of `I` up (see [`FITTED_FROM`]) are fitted by least squares to
//!
//! ```text
//! v̄d = Rs·īd + Ve·sgn(īd) + v0
//! ```
//!
//! where each level's `v̄d` has its inductive part `Ld·Δi/Δt` taken off: the current's slope over the
//! averaging window (the difference of its two halves' means over their spacing) times the pulse
//! test's `Ld`. That part does not fade within the level: the current loop is tuned on a guessed
//! resistance before `Rs` is known, so its PI zero misses the winding's pole `Rs/Ld` and the step
//! response keeps a slow tail of that time constant (4.8 ms on the 48 V motor, 12 ms on the 2.2 kW
//! one), whose size grows with the step. The levels alternate in sign and grow, so the steps grow
//! with the level, and the tail's voltage grows with the current just as a resistance would: it was
//! the +1.5 % and +2.7 % that the 2.2 kW and 48 V motors read before (+0.6 % and +0.2 % with the
//! correction, at 40°), and it inflated the dead time by 6 to 10 %.
//!
//! `Rs` is the slope, `Ve` the sign-dependent voltage error along this axis and `v0` what does not depend
//! on the current (nothing, on a sound board: it absorbs a current-sensor offset's share). Each
//! coefficient's uncertainty is the residual scatter of the level means about the fit; the curve
//! `v̄d − Rs·īd` per level is kept ([`StaircaseEstimate::levels`]) to show what the fit left.
//!
//! A dead time `td` on a carrier of `fc` errs each leg by `Vdc·td·fc` against its current's sign; along a
//! current vector at electrical angle `θ` that is `Ve = Vdc·td·fc·g(θ)` with `g(θ) = (2/3)·Σ|cos(θ − φk)|`
//! over the phase axes `φk` (between 1.155 and 4/3). [`StaircaseEstimate::dead_time`] inverts it: the
//! equivalent dead time that the existing compensation (`foc_controller::deadtime`) is then given, which
//! covers the device drops too, as far as they follow the current's sign.
//!
//! Noise: what limits `Rs` is the inductive correction. The loop passes the sensor's noise into the
//! true current, and `Ld·Δi/Δt` over a window of length `T` carries it with a weight `1/T`: on the
//! 2.2 kW motor (`Ld` = 27 mH) 8 ms windows left `Rs` 1.4 % (1σ) off. So the fitted positive levels,
//! which carry the slope, are averaged over 40 ms; the negative ones (and the two first, unfitted
//! levels) only over 8 ms, and each level enters the fit weighted by the inverse variance of its
//! mean (the voltage's scatter and the slope's, from the current's).
//!
//! Rotor movement: positive levels pull the magnet towards the current, negative levels push it away,
//! and reluctance torque (for `Ld < Lq`) turns the rotor away from the d axis at either sign, at a rate
//! that grows with the detection's angle error. The levels alternate in sign and rise in size so that
//! each positive level realigns the rotor before the next negative one, and the negative levels are
//! short. A long positive level holds the rotor like a spring with no damper (a 48 V motor's rotor
//! swung by up to 10° mechanical about the current over 40 ms), so the q current damps it as in the
//! alignment start, without knowing `ψf` or `J`: the back-EMF `ω·ψf` is read from the q voltage the
//! loop commands (less `R·iq` on the guessed resistance), low-passed over 2.5 ms, and
//! `iq = −g·(e − e0)` brakes the swing, at most a quarter of the largest level. `e0` is the q voltage of
//! a still rotor for that sign of d current, learnt over the first two levels' windows: the dead-time
//! error is not along the current but along its sextant's centre, so up to half of it (of
//! `Ve` = 1.9 V on the built-in motor) lies along q, and braking that would drive the rotor instead.

use foc_controller::{CurrentControl, FocController, FocOutput, InputError};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::check;
use pmsm_model::frames::{Abc, Dq};

use super::lsq::{Mean, Normal};
use crate::current_mode;
use crate::fault::FaultReason;
use crate::model::Scalar;

/// The levels as fractions of [`StaircaseSettings::current`], in the order they are held.
pub const LEVELS: [f64; 8] = [0.4, -0.4, 0.6, -0.6, 0.8, -0.8, 1.0, -1.0];

/// Levels below this fraction of [`StaircaseSettings::current`] are kept on the curve but left out of the
/// fit: there the current's ripple crosses zero within a carrier period and the dead-time error fades
/// (on the built-in motor by 5 % at 0.7 A), which a sign cannot model.
pub const FITTED_FROM: f64 = 0.5;

/// Time constant of the back-EMF's low-pass filter in the swing damping (s).
const SWING_FILTER: f64 = 2.5e-3;
/// Time constant over which the still rotor's q voltage follows the q voltage within a level (s): well
/// below the swing's frequencies, to follow the dead-time error's share along q as the current grows.
const SWING_BASELINE: f64 = 50e-3;

/// How the staircase is run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaircaseSettings<T> {
    /// The largest level `I` (A).
    pub current: T,
    /// Time each level is held before averaging starts, and the discharge time at the end (s).
    pub settle: T,
    /// Averaging time of each positive level (s).
    pub average: T,
    /// Averaging time of each negative level and of the two first, unfitted ones (s): shorter than
    /// the positive levels', because a negative d current pushes the magnet off its axis while a
    /// positive one pulls it back (see the module documentation).
    pub average_short: T,
    /// The d-axis inductance (H) the current's slope over each averaging window is multiplied by to
    /// remove the inductive voltage from the level's mean (0: no correction).
    pub inductance: T,
    /// Gain of the swing damping (A of q current per V of back-EMF, 0: none; see the module
    /// documentation).
    pub damping: T,
    /// The resistance (Ω) the q current's drop is taken off the q voltage with, to read the back-EMF.
    pub resistance: T,
}

impl<T: Scalar> StaircaseSettings<T> {
    /// Levels up to 25 % of the current limit `max_current` (A), 6 ms to settle, the fitted positive
    /// levels averaged over 40 ms and the rest over 8 ms: 214 ms at `Ts` = 500 µs, the inductive
    /// voltage removed with the d-axis inductance `inductance` (H, from the pulse test). The current
    /// loop's fast pole settles in about 4 ms at its 1000 rad/s; its slow one, where the loop's guessed
    /// resistance misses the winding's, does not (see the module documentation). The swing damping's
    /// gain is `τ/Lq` with `τ` its filter's time constant (2.5 ms): through the filter the q loop then
    /// sees its own inductive voltage with a gain of at most one. `resistance` is the loop's guess.
    pub fn fitted(max_current: T, inductance: T, lq: T, resistance: T) -> Self {
        Self {
            current: T::of(0.25) * max_current,
            settle: T::of(6e-3),
            average: T::of(40e-3),
            average_short: T::of(8e-3),
            inductance,
            damping: T::of(SWING_FILTER) / lq,
            resistance,
        }
    }

    /// The samples to settle, then to average each level, at control period `ts`.
    fn samples(&self, ts: T) -> (usize, [usize; 8]) {
        let n = |t: T| Float::ceil(t / ts - T::of(1e-9)).to_f64().max(0.0) as usize;
        let (long, short) = (n(self.average).max(2), n(self.average_short).max(2));
        (n(self.settle), LEVELS.map(|f| if f >= FITTED_FROM { long } else { short }))
    }

    /// The time the staircase takes at control period `ts` (s).
    ///
    /// ```
    /// let s = sensorless_drive::commission::StaircaseSettings::<f64>::fitted(15.0, 5e-3, 7e-3, 1.0);
    /// // Nine settling times, three long windows and five short ones.
    /// assert!((s.duration(500e-6) - (9.0 * 6e-3 + 3.0 * 40e-3 + 5.0 * 8e-3)).abs() < 1e-12);
    /// ```
    pub fn duration(&self, ts: T) -> T {
        let (settle, average) = self.samples(ts);
        T::of(((LEVELS.len() + 1) * settle + average.iter().sum::<usize>()) as f64) * ts
    }

    /// Checks the settings against the current limit `max_current` (A); the error names the field.
    ///
    /// # Errors
    /// `current` outside `(0, max_current]`, `settle` outside `[0, 1]` s, `average` or
    /// `average_short` outside `(0, 1]` s, `inductance` negative or above 10 H.
    pub fn validate(&self, max_current: T) -> Result<(), FieldError> {
        check("current", self.current, |i| i > T::zero() && i <= max_current, "in (0, max_current] A")?;
        check("settle", self.settle, |s| s >= T::zero() && s <= T::one(), "in [0, 1] s")?;
        check("average", self.average, |a| a > T::zero() && a <= T::one(), "in (0, 1] s")?;
        check("average_short", self.average_short, |a| a > T::zero() && a <= T::one(), "in (0, 1] s")?;
        check("inductance", self.inductance, |l| l >= T::zero() && l <= T::of(10.0), "in [0, 10] H")?;
        Ok(())
    }
}

/// One level's averages.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Level<T> {
    /// Mean measured d current (A).
    pub i_d: T,
    /// Mean commanded d voltage (V), less the inductive voltage of the current's slope over the window.
    pub v_d: T,
    /// Standard error of `v_d` (V): the voltage samples' scatter and the slope correction's, from the
    /// current samples' (the fit's relative weight of the level).
    pub v_sigma: T,
}

/// The result of a staircase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaircaseEstimate<T> {
    /// Stator resistance (Ω).
    pub rs: T,
    /// Its standard deviation (Ω).
    pub rs_sigma: T,
    /// Sign-dependent voltage error along the measured axis (V): the inverter applies
    /// `v_cmd − Ve·sgn(i)`.
    pub voltage_error: T,
    /// Its standard deviation (V).
    pub voltage_error_sigma: T,
    /// The current-independent term `v0` (V).
    pub offset: T,
    /// The electrical angle the current was held along (rad).
    pub angle: T,
    /// The level means, in the order of [`LEVELS`].
    pub levels: [Level<T>; 8],
}

impl<T: Scalar> StaircaseEstimate<T> {
    /// The geometry factor `g(θ) = (2/3)·Σ|cos(θ − φk)|` of a current vector at electrical angle `angle`
    /// (see the module documentation).
    ///
    /// ```
    /// use sensorless_drive::commission::StaircaseEstimate;
    /// assert!((StaircaseEstimate::<f64>::geometry(0.0) - 4.0 / 3.0).abs() < 1e-12);
    /// assert!((StaircaseEstimate::<f64>::geometry(core::f64::consts::FRAC_PI_6) - 1.1547).abs() < 1e-4);
    /// ```
    pub fn geometry(angle: T) -> T {
        let third = T::of(2.0 * core::f64::consts::FRAC_PI_3);
        let s = (0..3).fold(T::zero(), |s, k| s + Float::abs(Float::cos(angle - third * T::of(k as f64))));
        T::of(2.0 / 3.0) * s
    }

    /// The equivalent dead time (s) and its standard deviation on a link of `dc_voltage` (V) with a
    /// carrier of `pwm_frequency` (Hz), never negative.
    pub fn dead_time(&self, dc_voltage: T, pwm_frequency: T) -> (T, T) {
        let per_second = dc_voltage * pwm_frequency * Self::geometry(self.angle);
        (Float::max(self.voltage_error / per_second, T::zero()), self.voltage_error_sigma / per_second)
    }
}

/// A staircase in progress (see the module documentation): call [`step`](Self::step) once per control
/// period with a controller whose dead-time compensation is off, until it
/// [`is_complete`](Self::is_complete), then read the [`estimate`](Self::estimate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaircaseMeasurement<T: Scalar> {
    angle: T,
    current: T,
    overcurrent: T,
    ts: T,
    settle: usize,
    /// Each level's averaging samples.
    average: [usize; 8],
    /// The level being held.
    level: usize,
    /// Samples into it.
    k: usize,
    voltage: [Mean<T>; 8],
    measured: [Mean<T>; 8],
    /// The sum of the measured current over the first half of each averaging window (the second
    /// half's follows from the whole window's mean).
    first_half: [T; 8],
    inductance: T,
    damping: T,
    resistance: T,
    /// The back-EMF read from the q voltage, low-passed (V).
    swing: T,
    /// The q voltage of a still rotor for positive and negative d currents (V): the mean over the
    /// last window of that sign.
    baseline: [T; 2],
    /// The q voltage over the current level's window.
    window: Mean<T>,
    /// The q voltage and current of the period that just ended.
    last: Option<(T, T)>,
    estimate: Option<StaircaseEstimate<T>>,
}

impl<T: Scalar> StaircaseMeasurement<T> {
    /// A staircase along the electrical angle `angle` (rad) at control period `sample_time` (s),
    /// tripping above `overcurrent` amperes of phase current.
    ///
    /// # Errors
    /// `settings.*` (against `overcurrent` as the limit), `angle` not finite, `sample_time` or
    /// `overcurrent` not finite and positive.
    pub fn new(
        angle: T,
        settings: StaircaseSettings<T>,
        sample_time: T,
        overcurrent: T,
    ) -> Result<Self, FieldError> {
        check("angle", angle, |_| true, "finite (rad)")?;
        check("sample_time", sample_time, |t| t > T::zero(), "finite and > 0 s")?;
        check("overcurrent", overcurrent, |i| i > T::zero(), "finite and > 0 A")?;
        settings.validate(overcurrent).map_err(|e| e.within("settings"))?;
        let (settle, average) = settings.samples(sample_time);
        Ok(Self {
            angle,
            current: settings.current,
            overcurrent,
            ts: sample_time,
            settle,
            average,
            level: 0,
            k: 0,
            voltage: [Mean::new(); 8],
            measured: [Mean::new(); 8],
            first_half: [T::zero(); 8],
            inductance: settings.inductance,
            damping: settings.damping,
            resistance: settings.resistance,
            swing: T::zero(),
            baseline: [T::zero(); 2],
            window: Mean::new(),
            last: None,
            estimate: None,
        })
    }

    /// Whether the staircase is over (every level and the discharge).
    pub fn is_complete(&self) -> bool {
        self.level >= LEVELS.len() && self.k >= self.settle
    }

    /// The result, available from the end of the last level on.
    pub fn estimate(&self) -> Option<&StaircaseEstimate<T>> {
        self.estimate.as_ref()
    }

    /// One control period with the measured phase currents `i_abc` (A) and DC-link voltage `dc_voltage`
    /// (V) through the current loop of `foc`: the controller's output for the coming period, or `None`
    /// once the staircase is complete (hold zero voltage).
    ///
    /// # Errors
    /// [`FaultReason::Overcurrent`] or [`FaultReason::InvalidSample`] for the measured currents,
    /// [`FaultReason::Controller`] for an input the controller refuses, and
    /// [`FaultReason::ResistanceMeasurement`] after the last level when the current did not follow the
    /// command (less than half the commanded span) or the fit gives no positive resistance.
    pub fn step<C>(
        &mut self,
        foc: &mut FocController<T, C>,
        i_abc: Abc<T>,
        dc_voltage: T,
    ) -> Result<Option<FocOutput<T>>, FaultReason<T>>
    where
        C: CurrentControl<T>,
        C::Error: From<InputError>,
    {
        if self.is_complete() {
            return Ok(None);
        }
        let level = self.level;
        let i_d_ref = LEVELS.get(level).map_or(T::zero(), |f| T::of(*f) * self.current);
        let i_dq_ref = Dq::new(i_d_ref, self.damping_current());
        let held = current_mode::step(foc, i_abc, dc_voltage, self.overcurrent, self.angle, i_dq_ref)?;
        let out = held.out;
        self.last = out.v_dq.map(|v| (v.q, out.i_dq.q));
        if level < LEVELS.len() && self.k >= self.settle {
            let v_d = held.v_dq.map_or(T::nan(), |v| v.d);
            self.voltage[level].push(v_d);
            self.measured[level].push(out.i_dq.d);
            if self.k - self.settle < self.average[level] / 2 {
                self.first_half[level] += out.i_dq.d;
            }
        }
        self.k += 1;
        if level < LEVELS.len() && self.k == self.settle + self.average[level] {
            self.baseline[usize::from(LEVELS[level] < 0.0)] = self.window.mean();
            self.window = Mean::new();
            self.level += 1;
            self.k = 0;
            if self.level == LEVELS.len() {
                self.estimate = Some(self.finish()?);
            }
        }
        Ok(Some(out))
    }

    /// The q current that brakes the rotor's swing: the back-EMF `ω ψf` read from the last period's
    /// q voltage, low-passed, less the still rotor's q voltage for this sign of d current (the mean
    /// over the last window of that sign), times the gain, bounded by a quarter of the largest level;
    /// none over the first two levels, which give the first baselines.
    fn damping_current(&mut self) -> T {
        let (level, k) = (self.level, self.k);
        let Some(&f) = LEVELS.get(level) else { return T::zero() };
        let side = usize::from(f < 0.0);
        if let Some((v_q, i_q)) = self.last {
            let emf = v_q - self.resistance * i_q;
            if Float::is_finite(emf) {
                let alpha = Float::min(self.ts / T::of(SWING_FILTER), T::one());
                self.swing += alpha * (emf - self.swing);
                if k > self.settle {
                    self.window.push(emf);
                }
                if level >= 2 {
                    let beta = Float::min(self.ts / T::of(SWING_BASELINE), T::one());
                    self.baseline[side] += beta * (emf - self.baseline[side]);
                }
            }
        }
        if level < 2 {
            return T::zero();
        }
        let limit = T::of(0.25) * self.current;
        let brake = -self.damping * (self.swing - self.baseline[side]);
        Float::max(Float::min(brake, limit), -limit)
    }

    fn finish(&self) -> Result<StaircaseEstimate<T>, FaultReason<T>> {
        let levels: [Level<T>; 8] = core::array::from_fn(|k| {
            // The halves' centres lie half a window apart, whether the window's length is even or odd.
            let (n, h) = (self.average[k], self.average[k] / 2);
            let spacing = T::of(n as f64 / 2.0) * self.ts;
            let total = self.measured[k].mean() * T::of(n as f64);
            let first = self.first_half[k] / T::of(h as f64);
            let second = (total - self.first_half[k]) / T::of((n - h) as f64);
            // The slope's own noise, from the current's scatter in the two halves.
            let halves = Float::sqrt(T::one() / T::of(h as f64) + T::one() / T::of((n - h) as f64));
            let slope_sigma = self.inductance * self.measured[k].std() * halves / spacing;
            Level {
                i_d: self.measured[k].mean(),
                v_d: self.voltage[k].mean() - self.inductance * (second - first) / spacing,
                v_sigma: Float::hypot(self.voltage[k].std_error(), slope_sigma),
            }
        });
        // Each level weighted by the inverse variance of its mean, so the long positive levels carry
        // the slope and the short negative ones mostly the sign-dependent error.
        let mut normal = Normal::<T, 3>::new();
        for l in levels.iter().filter(|l| Float::abs(l.i_d) >= T::of(FITTED_FROM) * self.current) {
            let sign = if l.i_d >= T::zero() { T::one() } else { -T::one() };
            let weight = T::one() / Float::max(l.v_sigma * l.v_sigma, T::of(1e-12));
            normal.push([l.i_d, sign, T::one()], l.v_d, weight);
        }
        let (lo, hi) = levels.iter().fold((T::infinity(), -T::infinity()), |(lo, hi), l| {
            (Float::min(lo, l.i_d), Float::max(hi, l.i_d))
        });
        let span = hi - lo;
        let commanded = T::of(2.0) * self.current;
        let fit = normal.solve();
        let rs = fit.map_or(T::nan(), |f| f.beta[0]);
        let Some(fit) = fit.filter(|_| span > T::of(0.5) * commanded && rs > T::zero()) else {
            return Err(FaultReason::ResistanceMeasurement {
                rs,
                current_span: span,
                commanded_span: commanded,
            });
        };
        // The levels' weights are relative: the voltage's scatter per sample is mostly the loop's
        // answer to the sensor's noise, which the slope correction partly cancels, so taken as
        // variances they would overstate the uncertainty about fivefold on the 2.2 kW motor. The
        // residual scatter about the fit sets the scale (three degrees of freedom).
        Ok(StaircaseEstimate {
            rs,
            rs_sigma: fit.sigma[0],
            voltage_error: fit.beta[1],
            voltage_error_sigma: fit.sigma[1],
            offset: fit.beta[2],
            angle: self.angle,
            levels,
        })
    }
}
