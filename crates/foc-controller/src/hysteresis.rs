//! Hysteresis current control: one two-level comparator per inverter leg, in the stator frame.
//!
//! The alternative to the dq PI that Chbeb et al. name. At each control sample
//! ([`CurrentControl::sample`]) the controller takes the dq reference (held to the current limit), the
//! angle θ and speed ω and the DC-link voltage. Between samples, at the fast rate
//! ([`CurrentControl::tick`]), it turns the reference with the rotor, `θ(τ) = θ + ω τ` with `τ` the
//! time since the sample, takes its phase currents `i*_abc` (inverse Park, inverse Clarke) and
//! compares each with the measured one: leg k's upper switch turns on when `i*_k − i_k > h/2`, off
//! when `i*_k − i_k < −h/2`, and otherwise stays as it was.
//!
//! **No modulator, no model.** The law needs neither the motor's parameters nor a voltage limit: each
//! leg applies the full DC link in the direction that reduces its error, so a step is as fast as the
//! inverter allows and back-EMF, cross-coupling and saliency are rejected without feedforward. The
//! price is a switching frequency that is not fixed but follows the voltage the motor needs.
//!
//! **The band is not `h/2`.** With the star point floating only two of the three currents are
//! independent and each phase voltage depends on all three legs (`v_k = Vdc (C_k − ΣC/3)`): when one
//! comparator switches, the other two phases see their voltage jump by `±Vdc/3`, and a phase whose
//! comparator sits inside its band may be driven the wrong way by its neighbours. The errors therefore
//! leave `±h/2`; the classic analysis bounds them by about `±h`. That is what the model shows: on
//! the Table III motor (316 V, `h` = 0.5 A, ticks of 1 µs, id = 0) the largest phase error in steady
//! state is 0.99–1.01 h at 1000 rpm and 5 A whatever the angle, 0.52–1.00 h at standstill
//! (depending on the angle), and at most 1.04 h from 2 to 10 A and standstill to 3000 rpm — the
//! excess over `h` is the current's movement within one tick. With ticks of 10 µs the band grows to
//! 1.26 h. Size `h` for the ripple you accept as **twice** the comparator's half-band: the current
//! stays within `±h`, not `±h/2` (`tests/hysteresis.rs` measures all of this).
//!
//! **Band against frequency.** Between a turn-on and the next turn-off of a leg its error crosses the
//! whole band, so the switching frequency goes as `1/h`. Away from standstill the comparators settle
//! into a pattern like SVPWM's — zero vector, two adjacent active vectors, the other zero vector, each
//! leg switching once per half cycle — which gives `f ≈ 1/(2 Δ L (1/Vm + 1/Vr))` per leg: under the
//! zero vector the error crosses the band (a distance Δ, from `h` to the band's width across its
//! corners) at `Vm/L`, `Vm` the voltage the motor needs, under the active ones at `Vr/L`,
//! `Vr = |v_active − v_m|`, with L between Ld and Lq. So the frequency is lowest at standstill, where
//! the motor only needs the resistive drop, and rises with the back-EMF. Measured with `h` = 0.5 A and
//! 1 µs ticks, per leg: 5.6–6.4 kHz at 1000 rpm and 5 A (the estimate brackets 1.7–6.8 kHz),
//! 7.5–8.3 kHz at 2000–3000 rpm. At standstill the pattern changes: long zero vectors broken by bursts
//! in which the error circles the band through all six active vectors, so the frequency depends
//! strongly on the angle, 0.6–7.9 kHz at 5 A. Against `h` (one-off runs at 1000 rpm): 3.0–3.3 kHz with
//! `h` = 1 A, 16.6–17.8 kHz with 0.2 A. Coarse ticks add switching of their own (10 µs ticks:
//! 9.6–10.6 kHz at 1000 rpm). The rise is as fast as the DC link allows:
//! iq from 0 to 90 % of 5 A in 165–191 µs at standstill and 195–232 µs at 1000 rpm, between the
//! closed forms for `2Vdc/3` and `Vdc/√3` acting along q (164–191 µs and 195–233 µs).
//!
//! **The voltage an observer needs.** The mean voltage over a sample is not known when it starts:
//! [`CurrentControl::applied_voltage`] returns the mean αβ voltage of the states chosen since the last
//! sample (each weighted by its hold, at the sampled DC-link voltage, for a star winding with a
//! floating neutral), which the drive's EKF takes for its prediction over that period.

use crate::error::{InputError, check_tick, positive};
use crate::reference::limit_current;
use crate::seams::{Actuation, CurrentCommand, CurrentControl, CurrentSample};
use pmsm_model::frames::{Abc, AlphaBeta, Dq, Rotation};
use pmsm_model::inverter::SwitchState;
use pmsm_model::{FieldError, Real};

/// Settings of a [`HysteresisController`] (A), validated by [`HysteresisController::new`].
///
/// ```
/// use foc_controller::{HysteresisConfig, HysteresisController};
/// let c = HysteresisController::new(HysteresisConfig { band: 0.5_f64, max_current: 15.0 }).unwrap();
/// assert_eq!(c.band(), 0.5);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HysteresisConfig<T> {
    /// Width `h` of each comparator's band (A, > 0): a leg switches when its error leaves `±h/2`.
    pub band: T,
    /// Current limit `Im` (A, > 0): longer dq references are scaled down to it.
    pub max_current: T,
}

/// What the last sample set for the ticks that follow it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sampled<T> {
    reference: Dq<T>,
    theta: T,
    omega: T,
    vdc: T,
}

/// Hysteresis (two-level comparator) current controller in abc: a [`CurrentControl`] that switches the
/// legs itself ([`Actuation::Switching`]). See the [module docs](self) for the law, its band and its
/// switching frequency.
///
/// ```
/// use foc_controller::{
///     Actuation, CurrentControl, CurrentSample, HysteresisConfig, HysteresisController,
/// };
/// use pmsm_model::frames::{Abc, AlphaBeta, Dq};
/// use pmsm_model::inverter::SwitchState;
/// let mut c = HysteresisController::new(HysteresisConfig { band: 0.5, max_current: 15.0 }).unwrap();
/// let s = CurrentSample {
///     i_ab: AlphaBeta::new(0.0, 0.0),
///     theta: 0.0,
///     omega: 0.0,
///     i_dq_ref: Dq::new(5.0, 0.0), // along phase a: 5 A in a, −2.5 A in b and c
///     dc_voltage: 316.0_f64,
///     ..Default::default()
/// };
/// let cmd = c.sample(&s).unwrap();
/// assert_eq!((cmd.actuation, cmd.v_ab), (Actuation::Switching, None));
/// // Every error is outside its band: a on, b and c off — the vector (100) on +a.
/// assert_eq!(c.tick(Abc::new(0.0, 0.0, 0.0), 1e-6).unwrap(), Some(SwitchState::S100));
/// let v = c.applied_voltage().unwrap();
/// assert!((v.alpha - 2.0 / 3.0 * 316.0).abs() < 1e-9 && v.beta.abs() < 1e-9);
/// assert_eq!(c.transitions(), 1);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HysteresisController<T> {
    band: T,
    half_band: T,
    max_current: T,
    sampled: Option<Sampled<T>>,
    /// Time since the last sample (s): the sum of the holds ticked since.
    tau: T,
    /// `∫ v_αβ dt` since the last sample (V s).
    volt_seconds: AlphaBeta<T>,
    state: SwitchState,
    transitions: u64,
}

impl<T: Real> HysteresisController<T> {
    /// Validates `config`; the error names `band` or `max_current`. The legs start off (000) and the
    /// controller makes no switching decision until its first sample.
    ///
    /// ```
    /// use foc_controller::{HysteresisConfig, HysteresisController};
    /// let e = HysteresisController::new(HysteresisConfig { band: 0.0_f64, max_current: 15.0 });
    /// let e = e.unwrap_err();
    /// assert!(e.field == "band" && e.value == 0.0);
    /// ```
    pub fn new(config: HysteresisConfig<T>) -> Result<Self, FieldError> {
        let band = positive("band", config.band)?;
        let max_current = positive("max_current", config.max_current)?;
        Ok(Self::idle(band, max_current))
    }

    /// The state after construction, for validated settings.
    fn idle(band: T, max_current: T) -> Self {
        Self {
            band,
            half_band: T::of(0.5) * band,
            max_current,
            sampled: None,
            tau: T::zero(),
            volt_seconds: AlphaBeta::default(),
            state: SwitchState::S000,
            transitions: 0,
        }
    }

    /// The band width `h` (A).
    ///
    /// ```
    /// use foc_controller::{HysteresisConfig, HysteresisController};
    /// let c = HysteresisController::new(HysteresisConfig { band: 0.2_f32, max_current: 10.0 }).unwrap();
    /// assert_eq!(c.band(), 0.2);
    /// ```
    pub fn band(&self) -> T {
        self.band
    }

    /// The current limit `Im` (A).
    ///
    /// ```
    /// use foc_controller::{HysteresisConfig, HysteresisController};
    /// let c = HysteresisController::new(HysteresisConfig { band: 0.2_f32, max_current: 10.0 }).unwrap();
    /// assert_eq!(c.max_current(), 10.0);
    /// ```
    pub fn max_current(&self) -> T {
        self.max_current
    }

    /// The switch states chosen by the last tick (000 before any).
    ///
    /// ```
    /// use foc_controller::{HysteresisConfig, HysteresisController};
    /// use pmsm_model::inverter::SwitchState;
    /// let c = HysteresisController::new(HysteresisConfig { band: 0.5_f64, max_current: 15.0 }).unwrap();
    /// assert_eq!(c.state(), SwitchState::S000);
    /// ```
    pub fn state(&self) -> SwitchState {
        self.state
    }

    /// Leg transitions (turn-on and turn-off edges, all three legs) since construction or reset.
    ///
    /// ```
    /// use foc_controller::{HysteresisConfig, HysteresisController};
    /// let c = HysteresisController::new(HysteresisConfig { band: 0.5_f64, max_current: 15.0 }).unwrap();
    /// assert_eq!(c.transitions(), 0);
    /// ```
    pub fn transitions(&self) -> u64 {
        self.transitions
    }

    /// The mean switching frequency per leg (Hz) if [`transitions`](Self::transitions) happened
    /// over `elapsed` seconds: a switching period has two edges, and there are three legs. `None`
    /// unless `elapsed` is finite and > 0. (The caller keeps the time: a sum of holds kept here would
    /// stop growing after seconds in `f32`.)
    ///
    /// ```
    /// use foc_controller::{CurrentControl, CurrentSample, HysteresisConfig, HysteresisController};
    /// use pmsm_model::frames::{Abc, Dq};
    /// let mut c = HysteresisController::new(HysteresisConfig { band: 0.5_f64, max_current: 15.0 }).unwrap();
    /// let s = CurrentSample { i_dq_ref: Dq::new(5.0, 0.0), dc_voltage: 316.0, ..Default::default() };
    /// c.sample(&s).unwrap();
    /// c.tick(Abc::new(0.0, 0.0, 0.0), 1e-3).unwrap(); // one edge (leg a on) in 1 ms
    /// assert_eq!(c.switching_frequency(1e-3), Some(1.0 / 6.0 / 1e-3));
    /// assert_eq!(c.switching_frequency(0.0), None);
    /// ```
    pub fn switching_frequency(&self, elapsed: T) -> Option<T> {
        positive("elapsed", elapsed).ok().map(|t| T::of(self.transitions as f64) / (T::of(6.0) * t))
    }
}

/// Switching: [`CurrentControl::tick`] decides the states. Both `sample` and `tick` check their inputs
/// first; an [`InputError`] leaves the controller untouched.
impl<T: Real> CurrentControl<T> for HysteresisController<T> {
    type Error = InputError;

    /// Stores the reference (held to `Im`), the angle, the speed and the DC-link voltage for the
    /// ticks until the next sample and restarts the mean applied voltage. `voltage_limited` reports a
    /// phase error at the sample beyond `2h`, twice what the interacting comparators let through: the
    /// current has got away (a step, or a DC link too low for the back-EMF) and the legs are applying
    /// full voltage to catch it.
    fn sample(&mut self, s: &CurrentSample<T>) -> Result<CurrentCommand<T>, InputError> {
        s.check()?;
        if s.v_injection != Dq::default() {
            let v = if s.v_injection.d != T::zero() { s.v_injection.d } else { s.v_injection.q };
            return Err(InputError {
                field: "v_injection",
                value: v.to_f64(),
                expected: "zero: a hysteresis controller injects nothing",
            });
        }
        let reference = limit_current(s.i_dq_ref, self.max_current).dq;
        let rotor = Rotation::new(s.theta);
        let i_dq = rotor.park(s.i_ab);
        let error = rotor.inverse_park(reference - i_dq).to_abc();
        // Not `h`: the errors reach ±h in normal operation, a little more with the tick's slip.
        let lost = T::of(2.0) * self.band;
        let outside = error.to_array().iter().any(|e| e.abs() > lost);
        self.sampled = Some(Sampled { reference, theta: s.theta, omega: s.omega, vdc: s.dc_voltage });
        self.tau = T::zero();
        self.volt_seconds = AlphaBeta::default();
        Ok(CurrentCommand {
            actuation: Actuation::Switching,
            v_ab: None,
            v_dq: None,
            i_dq,
            voltage_limited: outside,
        })
    }

    /// One comparator decision per leg for the phase currents `i_abc` (A) measured now; the state is
    /// held for `hold` (s, ≥ 0). `Ok(None)` before the first sample.
    fn tick(&mut self, i_abc: Abc<T>, hold: T) -> Result<Option<SwitchState>, InputError> {
        check_tick(i_abc, hold)?;
        let Some(s) = self.sampled else { return Ok(None) };
        let i_ref = Rotation::new(s.theta + s.omega * self.tau).inverse_park(s.reference).to_abc();
        let half = self.half_band;
        let leg = |k: usize| {
            let e = i_ref.phase(k) - i_abc.phase(k);
            if e > half {
                true
            } else if e < -half {
                false
            } else {
                self.state.leg(k)
            }
        };
        let next = SwitchState::new(leg(0), leg(1), leg(2));
        let edges = (next.bits() ^ self.state.bits()).count_ones();
        self.transitions = self.transitions.saturating_add(u64::from(edges));
        self.state = next;
        self.volt_seconds = self.volt_seconds + next.phase_voltages(s.vdc).to_alpha_beta() * hold;
        self.tau = self.tau + hold;
        Ok(Some(next))
    }

    /// The mean of the ticks' αβ voltages since the last sample, weighted by their holds; `None`
    /// before any hold.
    fn applied_voltage(&self) -> Option<AlphaBeta<T>> {
        (self.tau > T::zero()).then(|| self.volt_seconds * (T::one() / self.tau))
    }

    /// Forgets the sample, turns the legs off (000) and clears the mean and the transition count.
    fn reset(&mut self) {
        *self = Self::idle(self.band, self.max_current);
    }
}
