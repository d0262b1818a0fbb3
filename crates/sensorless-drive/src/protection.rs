//! What stops the drive and what lets it start again: the checks of every board sample, the
//! overcurrent trip, the estimator's divergence monitor, and the restart policy of the fault phase.
//!
//! Every check works on what a board measures (phase currents, DC-link voltage, time step) and on the
//! estimator's innovations; none reads anything a board could not know.

use ekf::NisMonitor;
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::{check, non_negative, positive};
use pmsm_model::frames::{Abc, Dq};

use crate::fault::{FaultReason, SensorCheck};
use crate::model::Scalar;

/// Samples in the NIS divergence window (20 ms at `Ts` = 500 µs).
pub const NIS_WINDOW: usize = 40;

/// Limits that move the drive to the fault phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorConfig<T> {
    /// Largest mean NIS over the last [`NIS_WINDOW`] samples (a consistent filter averages 2, the
    /// number of measured currents).
    pub nis_limit: T,
    /// Largest measured phase current, A. Must lie below the sensors' full scale
    /// ([`SensorSettings::full_scale`]), where a reading no longer says how large the current is.
    pub overcurrent: T,
    /// Lowest DC-link voltage (V).
    pub min_dc_voltage: T,
    /// Highest DC-link voltage (V).
    pub max_dc_voltage: T,
    /// Largest `|ia + ib + ic|` (A) for [`phase_sum_samples`](Self::phase_sum_samples) samples in a row.
    pub phase_sum: T,
    /// Samples in a row the phase-sum check must fail.
    pub phase_sum_samples: u16,
    /// Samples in a row a channel may read exactly the same value while the current vector turns.
    pub stuck_samples: u16,
    /// Largest mean of a phase current over many electrical periods (A).
    pub offset: T,
    /// Time constant of that mean (s); the check runs once the rotor has turned faster than
    /// [`check_speed`](Self::check_speed) for five of them.
    pub offset_time: T,
    /// Electrical speed (rad/s) above which the checks that need a turning current vector run (stuck
    /// channel, offset, open phase).
    pub check_speed: T,
    /// Electrical speed (rad/s): with the torque at its limit, a speed change of this much against the
    /// torque, held for [`overload_time`](Self::overload_time), is an overload; below it the rotor counts
    /// as stopped for the stall check.
    pub overload_speed: T,
    /// How long the speed must stay that far against the torque (s).
    pub overload_time: T,
    /// Time (s) at the torque limit without the speed getting `overload_speed` closer to its reference
    /// that is a stall: a stopped rotor, a load the limit torque only just balances, or an estimate
    /// that has lost the rotor and settled where its errors balance.
    pub stall_time: T,
}

impl<T: Scalar> MonitorConfig<T> {
    /// For the built-in motor and its 316 V link:
    /// - `nis_limit` = 200: 100 times the consistent mean, above the 10–135 that the ±10 % parameter
    ///   mismatch scenarios settle at, far below the thousands of a filter that has lost the rotor;
    /// - `overcurrent` = 18 A: 1.2 × Im, inside the ±20 A sensor range;
    /// - DC link within 60 %…130 % of 316 V;
    /// - phase sum below 0.5 A for 2 samples: 14 σ of the sum of three channels with 20 mA noise, so a
    ///   gain error of 5 % at 10 A, an inverted or a clipping channel shows within a millisecond;
    /// - no channel unchanged for 40 samples (20 ms) at speed;
    /// - phase means below 0.2 A over 0.1 s, above 100 rad/s electrical (190 rpm), where two first-order
    ///   stages of 0.1 s leave 1 mA of a 10 A fundamental;
    /// - overload: 10 rad/s electrical (19 rpm) against the torque at its limit for 10 ms; stall: 0.5 s at
    ///   the limit below that speed.
    pub fn chbeb2009() -> Self {
        Self {
            nis_limit: T::of(200.0),
            overcurrent: T::of(18.0),
            min_dc_voltage: T::of(0.6 * 316.0),
            max_dc_voltage: T::of(1.3 * 316.0),
            phase_sum: T::of(0.5),
            phase_sum_samples: 2,
            stuck_samples: 40,
            offset: T::of(0.2),
            offset_time: T::of(0.1),
            check_speed: T::of(100.0),
            overload_speed: T::of(10.0),
            overload_time: T::of(0.01),
            stall_time: T::of(0.5),
        }
    }

    /// Checks the limits; the error names the field.
    ///
    /// # Errors
    /// A limit that is not finite and positive, a DC window that is empty, or a sample count of zero.
    pub fn validate(&self) -> Result<(), FieldError> {
        positive("nis_limit", self.nis_limit)?;
        positive("overcurrent", self.overcurrent)?;
        positive("min_dc_voltage", self.min_dc_voltage)?;
        check(
            "max_dc_voltage",
            self.max_dc_voltage,
            |v| v > self.min_dc_voltage,
            "finite and > min_dc_voltage",
        )?;
        positive("phase_sum", self.phase_sum)?;
        positive("offset", self.offset)?;
        positive("offset_time", self.offset_time)?;
        non_negative("check_speed", self.check_speed)?;
        positive("overload_speed", self.overload_speed)?;
        non_negative("overload_time", self.overload_time)?;
        positive("stall_time", self.stall_time)?;
        for (field, n) in
            [("phase_sum_samples", self.phase_sum_samples), ("stuck_samples", self.stuck_samples)]
        {
            if n == 0 {
                return Err(FieldError::new(field, 0.0, "at least 1"));
            }
        }
        Ok(())
    }
}

/// What the drive knows of its current sensors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSettings<T> {
    /// Noise of each phase reading (A rms), from which the detected angle's standard deviation is
    /// estimated for the seed.
    pub noise_rms: T,
    /// The largest current a channel can read (A): a reading at it is clipped.
    pub full_scale: T,
}

impl<T: Scalar> SensorSettings<T> {
    /// 20 mA rms on a ±20 A range.
    pub fn chbeb2009() -> Self {
        Self { noise_rms: T::of(0.02), full_scale: T::of(20.0) }
    }

    /// Checks the settings against the overcurrent trip, which must lie inside the range.
    ///
    /// # Errors
    /// `noise_rms` negative or not finite, `full_scale` not above `overcurrent`.
    pub fn validate(&self, overcurrent: T) -> Result<(), FieldError> {
        non_negative("noise_rms", self.noise_rms)?;
        check("full_scale", self.full_scale, |f| f > overcurrent, "finite and above monitor.overcurrent")?;
        Ok(())
    }
}

/// When the drive leaves the fault phase by itself, at most `max_restarts` times: with the catch
/// configured ([`DriveSettings::catch`](crate::DriveSettings::catch)), `delay` after the fault with the
/// gates off, whatever the rotor does; without it, once the phase currents at zero voltage have stayed
/// below `standstill_current` for `delay` (a turning rotor drives current into the shorted winding, so
/// this waits for standstill).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPolicy<T> {
    /// Restarts allowed (0: a fault is final until [`Drive::restart`](crate::Drive::restart)).
    pub max_restarts: u32,
    /// Time in the fault phase (at standstill, without the catch) before a restart (s).
    pub delay: T,
    /// Phase current (A) below which the machine held at zero voltage is taken to be at standstill.
    pub standstill_current: T,
}

impl<T: Scalar> RestartPolicy<T> {
    /// Two restarts, each 20 ms after the fault (with the catch), or after 20 ms below 0.1 A (without;
    /// 10 rpm gives about 0.2 A of short-circuit current on the built-in motor).
    pub fn chbeb2009() -> Self {
        Self { max_restarts: 2, delay: T::of(0.02), standstill_current: T::of(0.1) }
    }

    /// Checks the policy; the error names the field.
    ///
    /// # Errors
    /// A delay or current that is negative or not finite.
    pub fn validate(&self) -> Result<(), FieldError> {
        non_negative("delay", self.delay)?;
        positive("standstill_current", self.standstill_current)?;
        Ok(())
    }
}

/// The fault, if any, in measured phase currents `i_abc` (A): a non-finite sample, or a phase above
/// `limit` (A).
#[inline]
pub(crate) fn current_fault<T: Scalar>(i_abc: Abc<T>, limit: T) -> Option<FaultReason<T>> {
    if let Some(&bad) = i_abc.to_array().iter().find(|i| !Float::is_finite(**i)) {
        return Some(FaultReason::InvalidSample { input: "currents", value: bad });
    }
    let peak = Float::max(Float::max(Float::abs(i_abc.a), Float::abs(i_abc.b)), Float::abs(i_abc.c));
    (peak > limit).then_some(FaultReason::Overcurrent { current: peak, limit })
}

/// The fault, if any, in a DC-link voltage that is not finite and positive, a time step that is negative
/// or not finite, or a link outside the monitor's window.
#[inline]
pub(crate) fn sample_fault<T: Scalar>(
    dc_voltage: T,
    dt: T,
    limits: &MonitorConfig<T>,
) -> Option<FaultReason<T>> {
    if !(Float::is_finite(dc_voltage) && dc_voltage > T::zero()) {
        Some(FaultReason::InvalidSample { input: "dc_voltage", value: dc_voltage })
    } else if !(Float::is_finite(dt) && dt >= T::zero()) {
        // Zero is a call at the same instant: right after a carrier restart that needed no wait.
        Some(FaultReason::InvalidSample { input: "dt", value: dt })
    } else if dc_voltage < limits.min_dc_voltage {
        Some(FaultReason::Undervoltage { dc_voltage, limit: limits.min_dc_voltage })
    } else if dc_voltage > limits.max_dc_voltage {
        Some(FaultReason::Overvoltage { dc_voltage, limit: limits.max_dc_voltage })
    } else {
        None
    }
}

/// The plausibility checks of the current sensors, run on every closed-loop sample.
///
/// - **Clipping**: a reading at the end of the range says only that the current is at least that large;
///   it is treated as an overcurrent. An ADC whose range has shrunk (a sagging reference) clips below
///   the configured range: its channel then sits flat at its largest reading while the phase sum fails.
/// - **Phase sum**: the currents of a star winding with a floating neutral sum to zero exactly; a gain
///   error, an inverted or a lost channel makes the sum follow one phase's current.
/// - **Stuck channel**: with the current vector turning, every reading changes from sample to sample
///   (the noise alone moves it by an LSB or more); one that repeats for many samples is stuck. With three
///   channels the phase sum fails first, and the channel that has not moved meanwhile is named.
/// - **Offset**: over many electrical periods each phase current averages zero; a drifting offset
///   does not. Two first-order stages of `offset_time` attenuate the fundamental as `(ω τ)⁻²`, but a
///   change of its amplitude leaves a transient of up to `A/(ω τ)`, so the limit is `offset` plus that
///   (with `A` the amplitude's recent peak): 0.6 A is found at 236 rad/s and 7 A, 0.3 A at 2094 rad/s.
/// - **Open phase**: a healthy phase stays below a tenth of the current vector's length for 3 % of an
///   electrical period at each zero crossing; one that stays there for an eighth of a period (and three
///   samples), while the loops have wanted at least half their current's length in it, carries
///   nothing. The loops' wish tells a controlled transient from a broken wire: in a catch at −300 rpm
///   the current vector stood still in the stator frame for 6 ms, a healthy phase near zero all along,
///   with the reference wanting at most a quarter of its length there. A broken wire stops a phase
///   whose reference turns on: an eighth of a period after a zero crossing it wants 0.7 of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SensorMonitor<T> {
    phase_sum_count: u16,
    channels: [Channel<T>; 3],
    /// Time turning above the check speed since the means were last unsettled (s).
    turning: T,
    /// The current vector's amplitude, held at its peaks and fading over `offset_time` (A).
    peak: T,
}

/// The current the loops want at a sample: their reference (A) and the angle (rad) that turns it into
/// the stator frame; zero while no loop runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Wanted<T> {
    pub(crate) i_dq: Dq<T>,
    pub(crate) angle: T,
}

impl<T: Scalar> Wanted<T> {
    /// No current wanted.
    pub(crate) fn none() -> Self {
        Self { i_dq: Dq { d: T::zero(), q: T::zero() }, angle: T::zero() }
    }

    /// The phase currents wanted, and the length of their vector.
    #[inline(never)]
    fn phases(&self) -> ([T; 3], T) {
        let (d, q) = (self.i_dq.d, self.i_dq.q);
        (self.i_dq.to_alpha_beta(self.angle).to_abc().to_array(), Float::sqrt(d * d + q * q))
    }
}

/// What the monitor remembers of one current channel.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Channel<T> {
    last: T,
    /// Samples in a row with exactly the previous reading, while turning.
    unchanged: u16,
    /// The two stages of the running mean.
    mean: [T; 2],
    /// Time the phase has stayed near zero, while turning (s).
    quiet: T,
    /// Whether, in that time, the loops have wanted at least half their current's length in it.
    demanded: bool,
    /// Time it has carried less than a fifth of the current's recent peak since the loops wanted at
    /// least 0.3 of that peak there (s).
    starved: T,
    /// The size of the current the loops want in it at this sample (A).
    wanted: T,
}

impl<T: Scalar> SensorMonitor<T> {
    pub(crate) fn new() -> Self {
        let z = T::zero();
        let channel =
            Channel { last: z, unchanged: 0, mean: [z; 2], quiet: z, demanded: false, starved: z, wanted: z };
        Self { phase_sum_count: 0, channels: [channel; 3], turning: z, peak: z }
    }

    /// What a failed phase sum says about the channels: one that has not moved while the sum went wrong
    /// is the culprit — clipped if it sits at the largest reading of the three and above half the trip
    /// (an ADC at its rail, wherever that rail now is), stuck otherwise; with none, a gain error.
    fn diagnose(&self, limits: &MonitorConfig<T>, i: [T; 3], sum: T) -> FaultReason<T> {
        // Flat over the failing samples: unchanged at every one but the first.
        let flat = limits.phase_sum_samples.saturating_sub(1).max(1);
        let Some(k) = (0..3).find(|&k| self.channels[k].unchanged >= flat) else {
            return FaultReason::Sensor { check: SensorCheck::PhaseSum, phase: None, value: sum };
        };
        let largest = i.iter().all(|x| Float::abs(*x) <= Float::abs(i[k]));
        if largest && Float::abs(i[k]) > T::of(0.5) * limits.overcurrent {
            FaultReason::SensorClipped { phase: k as u8, current: i[k] }
        } else {
            FaultReason::Sensor { check: SensorCheck::Stuck, phase: Some(k as u8), value: i[k] }
        }
    }

    /// The phase that has stayed near zero, while turning, for `fraction` of an electrical period at the
    /// electrical speed `omega` (and for more than 2.5 samples of `dt`). The check for an open phase
    /// asks an eighth.
    pub(crate) fn quiet_for(&self, fraction: T, omega: T, dt: T) -> Option<u8> {
        // `quiet > fraction·τ/|ω|`, multiplied out: most samples have no quiet channel, and none of them
        // pays for the division.
        let w = Float::max(Float::abs(omega), T::of(1e-3));
        let quiet = |q: T| q > T::of(2.5) * dt && q * w > fraction * T::TAU();
        (0..3).find(|&k| quiet(self.channels[k].quiet)).map(|k| k as u8)
    }

    /// The phase to blame for a diverging estimator, at electrical speed `omega` and time step `dt`: one
    /// quiet for a sixteenth of a period, or one starved: below a fifth of the current's recent peak
    /// since the loops wanted 0.3 of that peak there. An open phase makes the estimator diverge within a
    /// sample or two (its model drives current where none can flow), before the sensor check's eighth
    /// of a period, and may take the other phases' current down with it (below the check's
    /// `turning` level); a lost rotor leaves the currents following their reference.
    pub(crate) fn open_at_divergence(&self, omega: T, dt: T) -> Option<u8> {
        // When the open phase takes the others' current down too, more than one is starved: the open
        // one has been for longest, and at the first sample it is the one the loops wanted most in.
        let c = &self.channels;
        let deficit = |k: usize| c[k].wanted - Float::abs(c[k].last);
        let worse = |j: usize, k: usize| {
            c[j].starved > c[k].starved || (c[j].starved == c[k].starved && deficit(j) > deficit(k))
        };
        let starved = (0..3)
            .filter(|&k| c[k].starved > T::zero())
            .reduce(|j, k| if worse(k, j) { k } else { j })
            .map(|k| k as u8);
        // A phase opened at its reference's zero crossing is not starved yet when the estimator has
        // diverged, but quiet.
        self.quiet_for(T::of(0.0625), omega, dt).or(starved)
    }

    /// Checks one sample of finite currents `i_abc` against `limits`, with the current the loops want
    /// at this sample `wanted` (zero while no loop runs), the estimated electrical speed `omega` and the
    /// time step `dt`.
    pub(crate) fn check(
        &mut self,
        limits: &MonitorConfig<T>,
        full_scale: T,
        i_abc: Abc<T>,
        wanted: Wanted<T>,
        omega: T,
        dt: T,
    ) -> Option<FaultReason<T>> {
        let i = i_abc.to_array();
        let clip = full_scale * T::of(0.999);
        if let Some(k) = (0..3).find(|&k| Float::abs(i[k]) >= clip) {
            return Some(FaultReason::SensorClipped { phase: k as u8, current: i[k] });
        }
        // The readings are below the full scale here: the plain root cannot overflow, and costs a
        // fraction of `hypot`'s library call.
        let ab = i_abc.to_alpha_beta();
        let amplitude = Float::sqrt(ab.alpha * ab.alpha + ab.beta * ab.beta);
        let turning = Float::abs(omega) > limits.check_speed && amplitude > T::of(0.05) * limits.overcurrent;
        let k_mean = Float::min(dt / limits.offset_time, T::one());
        self.peak = Float::max(amplitude, self.peak - k_mean * self.peak);
        // Whether the loops wanted a quiet phase to carry current tells a broken wire from a current
        // vector that stands still in the stator frame for a while (its q current growing as the rotor
        // turns under it, in a catch's transient), which leaves a healthy phase near zero for longer
        // than an eighth of a period, but with the loops wanting it near zero too.
        // Only a phase below a fifth of the peak can be quiet or starved (`amplitude ≤ peak`): the wish
        // is turned into the stator frame only then, out of line, which keeps it out of the step's
        // common path (inlined, the rotation made the adaptive drive's step 20 % slower).
        let low = T::of(0.2) * self.peak;
        let (w, wanted_amplitude) = if i.iter().any(|x| Float::abs(*x) < low) {
            wanted.phases()
        } else {
            ([T::zero(); 3], T::zero())
        };
        for ((c, &x), &w) in self.channels.iter_mut().zip(&i).zip(&w) {
            c.unchanged = if turning && x == c.last { c.unchanged + 1 } else { 0 };
            c.last = x;
            c.mean[0] = c.mean[0] + k_mean * (x - c.mean[0]);
            c.mean[1] = c.mean[1] + k_mean * (c.mean[0] - c.mean[1]);
            let near_zero = Float::abs(x) < T::of(0.1) * amplitude;
            let quiet = turning && near_zero;
            c.quiet = if quiet { c.quiet + dt } else { T::zero() };
            // Against the amplitude's recent peak: an open phase may take the others' current and the
            // loops' reference down with it, and a lost rotor swings the reference about (a tenth of
            // the peak one sample, the whole the next). A fifth, not a tenth: a winding opened by a
            // bad contact may still leak as it opens (500 Ω left 12 % of a light load's current at 540 V, and a
            // tenth named only 411 of 540 open phases on the 2.2 kW motor, against 507). A tenth to
            // begin with, so that a phase only passing through zero is not starved at once.
            let starving = if c.starved > T::zero() {
                Float::abs(x) < T::of(0.2) * self.peak
            } else {
                Float::abs(x) < T::of(0.1) * self.peak && Float::abs(w) > T::of(0.3) * self.peak
            };
            c.starved = if starving { c.starved + dt } else { T::zero() };
            c.wanted = Float::abs(w);
            c.demanded = quiet && (c.demanded || Float::abs(w) > T::of(0.5) * wanted_amplitude);
        }
        let sum = i[0] + i[1] + i[2];
        self.phase_sum_count = if Float::abs(sum) > limits.phase_sum { self.phase_sum_count + 1 } else { 0 };
        if self.phase_sum_count >= limits.phase_sum_samples {
            return Some(self.diagnose(limits, i, sum));
        }
        self.turning = if Float::abs(omega) > limits.check_speed { self.turning + dt } else { T::zero() };
        let c = &self.channels;
        if let Some(k) = (0..3).find(|&k| c[k].unchanged >= limits.stuck_samples) {
            return Some(FaultReason::Sensor {
                check: SensorCheck::Stuck,
                phase: Some(k as u8),
                value: i[k],
            });
        }
        if let Some(k) = self.quiet_for(T::of(0.125), omega, dt)
            && self.channels[usize::from(k)].demanded
        {
            return Some(FaultReason::OpenPhase { phase: k });
        }
        // What of the fundamental gets through the means: a change of the current's amplitude leaves a
        // transient of up to `A/(ω τ)` in the first stage, which the second only halves; at a low
        // electrical frequency that is tenths of an ampere (a 2 → 14 A step at 150 rad/s read 0.20 A).
        // `|mean| > offset + peak / s` with `s ≥ 1`, multiplied out by `s`.
        let s = Float::max(Float::abs(omega) * limits.offset_time, T::one());
        let offset = |m: T| (Float::abs(m) - limits.offset) * s > self.peak;
        if self.turning > T::of(5.0) * limits.offset_time
            && let Some(k) = (0..3).find(|&k| offset(c[k].mean[1]))
        {
            return Some(FaultReason::Sensor {
                check: SensorCheck::Offset,
                phase: Some(k as u8),
                value: c[k].mean[1],
            });
        }
        None
    }
}

/// The overload and stall checks: the torque at its limit while the speed moves against it, or while
/// the speed makes no progress towards its reference.
///
/// "Against the torque" is measured from the speed at which the limit was reached, so a drive that
/// accelerates or decelerates at its limit in the direction of its torque (a speed step, a reversal)
/// never trips; a load larger than the limit torque trips as soon as it has pulled the speed
/// `overload_speed` the other way — before the rotor can turn backwards. "No progress" is measured from
/// the closest the speed has come to its reference since the limit was reached: a drive at its limit
/// closes that gap, one that has not closed it by `overload_speed` more within `stall_time` is stuck,
/// whatever the speed it is stuck at (a rotor held at standstill, or an estimate that has lost the
/// rotor and settled, its current at the limit, where its own errors balance).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MotionMonitor<T> {
    /// Speed when the limit was reached, and the torque's sign then.
    limited_from: Option<(T, T)>,
    /// Time the speed has stayed `overload_speed` against the torque (s).
    against: T,
    /// The smallest `|speed_ref − ω|` since the limit was reached, and the time since it last shrank
    /// by `overload_speed` (s).
    closest: Option<T>,
    stalled: T,
}

impl<T: Scalar> MotionMonitor<T> {
    pub(crate) fn new() -> Self {
        Self { limited_from: None, against: T::zero(), closest: None, stalled: T::zero() }
    }

    /// One closed-loop sample: the reference and estimated speed (electrical rad/s), whether the current
    /// limit acted, the torque-producing current reference `i_q_ref` (A) and the time step.
    pub(crate) fn check(
        &mut self,
        limits: &MonitorConfig<T>,
        speed_ref: T,
        omega: T,
        limited: bool,
        i_q_ref: T,
        dt: T,
    ) -> Option<FaultReason<T>> {
        if !limited {
            *self = Self::new();
            return None;
        }
        let (start, torque) = *self.limited_from.get_or_insert((omega, Float::signum(i_q_ref)));
        let falling_away = torque * (omega - start) < -limits.overload_speed;
        self.against = if falling_away { self.against + dt } else { T::zero() };
        if falling_away && self.against >= limits.overload_time {
            return Some(FaultReason::Overload { speed: omega, speed_ref });
        }
        let gap = Float::abs(speed_ref - omega);
        let closest = *self.closest.get_or_insert(gap);
        if gap < closest - limits.overload_speed {
            self.closest = Some(gap);
            self.stalled = T::zero();
        } else {
            self.stalled += dt;
        }
        (self.stalled >= limits.stall_time).then_some(FaultReason::Stall { speed: omega })
    }
}

/// The divergence monitor: the mean NIS over a sliding window against its limit.
#[derive(Debug, Clone)]
pub(crate) struct Divergence<T: Scalar> {
    window: NisMonitor<T, NIS_WINDOW>,
    limit: T,
}

impl<T: Scalar> Divergence<T> {
    pub(crate) fn new(limit: T) -> Result<Self, ekf::Error> {
        Ok(Self { window: NisMonitor::new(2, T::of(0.99))?, limit })
    }

    /// Takes this sample's NIS; the fault once the window is full and its mean is above the limit.
    #[inline]
    pub(crate) fn push(&mut self, nis: T) -> Option<FaultReason<T>> {
        self.window.push(nis);
        let mean = self.window.mean()?;
        (mean > self.limit).then_some(FaultReason::Divergence { mean_nis: mean, limit: self.limit })
    }

    pub(crate) fn clear(&mut self) {
        self.window.clear();
    }
}

/// The fault phase's wait for standstill.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StandstillWait<T> {
    /// Time the currents have stayed below the standstill level, counted to the end of the coming hold.
    quiet: T,
}

impl<T: Scalar> StandstillWait<T> {
    pub(crate) fn new() -> Self {
        Self { quiet: T::zero() }
    }

    /// One fault-phase sample with measured currents `i_abc`, followed by a hold of `hold` seconds at
    /// zero voltage.
    pub(crate) fn sample(&mut self, policy: &RestartPolicy<T>, i_abc: Abc<T>, hold: T) {
        let moving = i_abc.to_array().iter().any(|i| !(Float::abs(*i) <= policy.standstill_current));
        self.quiet = if moving { T::zero() } else { self.quiet + hold };
    }

    /// A fault-phase sample that only counts time: the hold of `hold` seconds that follows it.
    pub(crate) fn elapse(&mut self, hold: T) {
        self.quiet += hold;
    }

    /// Whether the rotor has stood still for the policy's delay.
    pub(crate) fn ready(&self, policy: &RestartPolicy<T>) -> bool {
        self.quiet >= policy.delay
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_model::frames::AlphaBeta;

    const TS: f64 = 500e-6;

    /// The wish `ab` given in the stator frame (at angle zero, d is α and q is β).
    fn stator(ab: AlphaBeta<f64>) -> Wanted<f64> {
        Wanted { i_dq: Dq { d: ab.alpha, q: ab.beta }, angle: 0.0 }
    }

    /// Runs the monitor over `n` samples at the limit with the speed `omega(k)` and the reference
    /// `speed_ref`; the first fault and its sample.
    fn limited_run(
        speed_ref: f64,
        omega: impl Fn(usize) -> f64,
        n: usize,
    ) -> Option<(usize, FaultReason<f64>)> {
        let limits = MonitorConfig::<f64>::chbeb2009();
        let mut m = MotionMonitor::new();
        (0..n).find_map(|k| m.check(&limits, speed_ref, omega(k), true, 15.0, TS).map(|f| (k, f)))
    }

    /// The sensor monitor over `seconds` of a current vector of amplitude `amplitude(t)` turning at
    /// `omega` (rad/s), phase a read `offset` A high and b, c half that low (so that the phase sum holds);
    /// the first fault and its time.
    fn sensor_run(
        omega: f64,
        amplitude: impl Fn(f64) -> f64,
        offset: f64,
        seconds: f64,
    ) -> Option<(f64, FaultReason<f64>)> {
        let limits = MonitorConfig::<f64>::chbeb2009();
        let mut m = SensorMonitor::new();
        (0..(seconds / TS) as usize).find_map(|k| {
            let t = k as f64 * TS;
            // The loops get the current they want.
            let wanted = AlphaBeta::new(amplitude(t) * (omega * t).cos(), amplitude(t) * (omega * t).sin());
            let i = wanted.to_abc();
            // Quantised as a 12-bit ADC over ±20 A would: every reading moves from sample to sample.
            let q = |x: f64| (x / (40.0 / 4096.0)).round() * (40.0 / 4096.0);
            let i = Abc::new(q(i.a + offset), q(i.b - 0.5 * offset), q(i.c - 0.5 * offset));
            m.check(&limits, 20.0, i, stator(wanted), omega, TS).map(|f| (t, f))
        })
    }

    #[test]
    fn a_step_of_the_current_at_a_low_frequency_is_not_an_offset() {
        // 2 → 14 A at 0.6 s, at 236 rad/s electrical (750 rpm on 3 pole pairs): the running means see the
        // step's transient, not an offset.
        for omega in [150.0, 236.0, 524.0] {
            let step = |t: f64| if t < 0.6 { 2.0 } else { 14.0 };
            assert_eq!(sensor_run(omega, step, 0.0, 1.5), None, "{omega} rad/s");
        }
    }

    #[test]
    fn an_offset_is_found_on_its_channel() {
        for (omega, offset) in [(236.0, 0.6), (524.0, 0.5), (2094.0, 0.3)] {
            let f = sensor_run(omega, |_| 7.0, offset, 2.0);
            assert!(
                matches!(
                    f,
                    Some((_, FaultReason::Sensor { check: SensorCheck::Offset, phase: Some(0), .. }))
                ),
                "{omega} rad/s, {offset} A: {f:?}"
            );
        }
    }

    #[test]
    fn a_drive_accelerating_at_its_limit_is_not_stuck() {
        // 0 → 500 rad/s at 1000 rad/s² (0.5 s at the limit): always closing the gap.
        assert_eq!(limited_run(520.0, |k| k as f64 * TS * 1000.0, 1000), None);
    }

    #[test]
    fn a_speed_stuck_at_the_limit_is_a_stall_whatever_the_speed() {
        let limits = MonitorConfig::<f64>::chbeb2009();
        let samples = (limits.stall_time / TS).round() as usize;
        for stuck in [0.0, -42.0, 300.0] {
            let (k, f) = limited_run(520.0, |k| stuck + 2.0 * (k as f64 * 0.1).sin(), 2 * samples).unwrap();
            assert!(matches!(f, FaultReason::Stall { .. }), "{stuck}: {f:?}");
            assert!(k + 1 >= samples && k <= samples + 1, "{stuck}: after {k} samples");
        }
    }

    #[test]
    fn leaving_the_limit_forgets_the_gap() {
        let limits = MonitorConfig::<f64>::chbeb2009();
        let mut m = MotionMonitor::new();
        let half = (0.6 * limits.stall_time / TS) as usize;
        for _ in 0..half {
            assert_eq!(m.check(&limits, 520.0, 100.0, true, 15.0, TS), None);
        }
        assert_eq!(m.check(&limits, 520.0, 100.0, false, 15.0, TS), None);
        for _ in 0..half {
            assert_eq!(m.check(&limits, 520.0, 100.0, true, 15.0, TS), None);
        }
    }

    /// A 10 A current vector at `angle` (rad) in the stator frame.
    fn vector(angle: f64) -> AlphaBeta<f64> {
        AlphaBeta::new(10.0 * angle.cos(), 10.0 * angle.sin())
    }

    /// 10 A at 150 rad/s (an eighth of a period is 5.2 ms) whose vector stands still in the stator frame
    /// for 20 ms at −30°, perpendicular to phase c's axis (c carries nothing, a and b ±8.7 A), the loops
    /// wanting `wanted(t)`; the first fault.
    fn standing_vector(wanted: impl Fn(f64) -> AlphaBeta<f64>) -> Option<FaultReason<f64>> {
        let limits = MonitorConfig::<f64>::chbeb2009();
        let mut m = SensorMonitor::new();
        let still = vector((-30f64).to_radians()).to_abc();
        (0..40).find_map(|k| m.check(&limits, 20.0, still, stator(wanted(k as f64 * TS)), 150.0, TS))
    }

    #[test]
    fn a_quiet_phase_is_open_only_if_the_loops_wanted_current_in_it() {
        // A controlled transient: the reference stands still too, and the phase is quiet by design.
        assert_eq!(standing_vector(|_| vector((-30f64).to_radians())), None);
        // A broken wire: the reference turns on at 150 rad/s while the current cannot follow.
        let turning = |t: f64| vector((-30f64).to_radians() + 150.0 * t);
        assert_eq!(standing_vector(turning), Some(FaultReason::OpenPhase { phase: 2 }));
    }
}
