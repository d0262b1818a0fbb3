//! The fixed-step plant simulator: motor (any [`MagneticModel`]), rotor and inverter.
//!
//! The state is the stator flux linkage in the stationary frame `(ψα, ψβ)`, the electrical speed `ω`
//! and the unwrapped electrical angle `θ`. Integrating flux (not current) lets any flux–current map,
//! saturating or not, be used without inverting an inductance matrix; currents follow from the
//! magnetic model in the rotor frame. Voltages are phase-to-neutral with the neutral floating, so only
//! their αβ part acts. Every input is held constant over the interval it is applied for, and RK4
//! sub-steps never straddle an inverter edge.

use crate::Real;
use crate::dq;
use crate::error::FieldError;
use crate::frames::{Abc, AlphaBeta, Dq, Rotation, wrap_2pi};
use crate::integrate::{Rate, rk4_step_from, substeps};
use crate::inverter::{Carrier, PwmMode, SwitchState, averaged_phase_voltages};
use crate::magnetics::MagneticModel;
use crate::mechanics::{Load, Rotor};
use crate::params::{InverterParams, MotorParams};

/// How the rotor moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RotorMode {
    /// Held at its angle with zero speed (standstill pulse tests).
    #[default]
    Locked,
    /// Driven at a constant speed (set with [`Simulator::set_speed`]).
    FixedSpeed,
    /// Free, accelerated by the electromagnetic torque against load and friction.
    Free,
}

/// Default largest RK4 sub-step (s): `ω h` = 0.02 rad at 4000 rpm on the built-in motor.
pub const DEFAULT_MAX_SUBSTEP: f64 = 10e-6;

/// Sub-steps after which the state's rotation is taken from `sin_cos` again rather than from the
/// angle-sum steps, each of which adds about one rounding: it then stays within a few ulps of the
/// exact one.
const RESYNC_SUBSTEPS: u32 = 64;

/// What the state's flux implies, evaluated once after every change of the state: the accessors read
/// it, and it is the first RK4 stage of the next sub-step.
#[derive(Debug, Clone, Copy)]
struct Evaluated<T> {
    /// The rotation by the state's angle.
    rotation: Rotation<T>,
    /// Flux linkage in the rotor frame (Wb).
    psi: Dq<T>,
    /// Currents in the rotor frame (A).
    i: Dq<T>,
    /// Currents in the stationary frame (A).
    i_ab: AlphaBeta<T>,
}

impl<T: Real> Evaluated<T> {
    /// The evaluation at flux `psi` (stationary frame) seen through `rotation`.
    #[inline]
    fn at<M: MagneticModel<T>>(magnetics: &M, psi: AlphaBeta<T>, rotation: Rotation<T>) -> Self {
        let psi = rotation.park(psi);
        let i = magnetics.current(psi);
        Self { rotation, psi, i, i_ab: rotation.inverse_park(i) }
    }
}

/// The state of a [`Simulator`] at one instant (flux, speed, angle, time, the peak-current tracker),
/// saved by [`Simulator::snapshot`] to return to with [`Simulator::restore`]: a caller that looks ahead
/// (integrates an interval, then decides it went too far) needs no clone of the magnetic model.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<T> {
    x: [T; 4],
    time: T,
    peak_current: T,
    at: Evaluated<T>,
    turned: u32,
}

/// The RK4 stages of one sub-step from angle `theta`, whose rotation is `rotation`, under voltages `v`.
///
/// Each stage turns that rotation by its small angle step instead of taking a `sin_cos` of its angle
/// (which cost half the time). A type rather than a closure, so that its method can be inlined into
/// all three stages (as a closure it was left out of line), and free of side effects for the same
/// reason.
struct Stages<'a, T, M> {
    sim: &'a Simulator<T, M>,
    theta: T,
    rotation: Rotation<T>,
    v: AlphaBeta<T>,
}

impl<T: Real, M: MagneticModel<T>> Rate<T, 4> for Stages<'_, T, M> {
    #[inline(always)]
    fn rate(&mut self, _t: T, s: &[T; 4]) -> [T; 4] {
        let rotation = self.rotation.advanced(s[3] - self.theta);
        let e = Evaluated::at(&self.sim.magnetics, AlphaBeta::new(s[0], s[1]), rotation);
        self.sim.derivative(s, &e, self.v)
    }
}

/// A PMSM on a two-level inverter, integrated with fixed-step RK4.
#[derive(Debug, Clone)]
pub struct Simulator<T, M> {
    params: MotorParams<T>,
    /// The mechanical constants of `params`.
    rotor: Rotor<T>,
    magnetics: M,
    mode: RotorMode,
    load: Load<T>,
    x: [T; 4],
    time: T,
    max_substep: T,
    /// Resistance of each phase when they differ (a fault); `None` while all equal `Rs`.
    phase_resistance: Option<Abc<T>>,
    /// Largest phase current at the end of an interval since the last [`Simulator::take_peak_current`].
    peak_current: T,
    /// The state evaluated, with its rotation turned by the angle-sum steps since `Rotation::new`.
    at: Evaluated<T>,
    /// Sub-steps that turned the rotation since it last came from `Rotation::new`.
    turned: u32,
}

impl<T: Real, M: MagneticModel<T>> Simulator<T, M> {
    /// A simulator at rest: zero current, zero speed, θ = 0, t = 0.
    ///
    /// ```
    /// use pmsm_model::frames::Abc;
    /// use pmsm_model::magnetics::Linear;
    /// use pmsm_model::params::MotorParams;
    /// use pmsm_model::sim::{RotorMode, Simulator};
    /// let p = MotorParams::<f64>::chbeb2009();
    /// let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
    /// sim.step_voltages(Abc::new(10.0, -5.0, -5.0), 1e-3);
    /// assert!(sim.currents().a > 0.0);
    /// ```
    pub fn new(params: MotorParams<T>, magnetics: M, mode: RotorMode) -> Self {
        let psi0 = magnetics.flux(Dq::default());
        let at = Evaluated::at(&magnetics, AlphaBeta::new(psi0.d, psi0.q), Rotation::new(T::zero()));
        Self {
            params,
            rotor: Rotor::of(&params),
            magnetics,
            mode,
            load: Load::none(),
            x: [psi0.d, psi0.q, T::zero(), T::zero()],
            time: T::zero(),
            max_substep: T::of(DEFAULT_MAX_SUBSTEP),
            peak_current: T::zero(),
            phase_resistance: None,
            at,
            turned: 0,
        }
    }

    /// Gives the phases their own resistances (Ω): a bad connection, or an open phase as a resistance
    /// far above `Rs` (the current through it then vanishes; its time constant `L/R` must stay above
    /// about half the sub-step for RK4 to remain stable). `None` returns to `Rs` in every phase.
    ///
    /// With a floating neutral the neutral voltage is the mean of the terminal voltages less that of
    /// the resistive drops, so only the αβ part of the drops acts: `dψαβ/dt = vαβ − Clarke(R_k i_k)`.
    ///
    /// ```
    /// use pmsm_model::frames::Abc;
    /// use pmsm_model::magnetics::Linear;
    /// use pmsm_model::params::MotorParams;
    /// use pmsm_model::sim::{RotorMode, Simulator};
    /// let p = MotorParams::<f64>::chbeb2009();
    /// let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
    /// sim.set_phase_resistances(Some(Abc::new(p.rs(), p.rs(), 500.0)));
    /// sim.set_max_substep(2e-6);
    /// sim.step_voltages(Abc::new(20.0, -10.0, -10.0), 5e-3);
    /// let i = sim.currents();
    /// assert!(i.c.abs() < 0.01 * i.a.abs() && (i.a + i.b).abs() < 0.01 * i.a.abs());
    /// ```
    pub fn set_phase_resistances(&mut self, r: Option<Abc<T>>) {
        self.phase_resistance = r.filter(|r| r.to_array().iter().all(|x| x.is_finite() && *x >= T::zero()));
    }

    /// Gives the magnet the flux `psi_f` (Wb; [`MagneticModel::with_magnet_flux`]), keeping the dq
    /// currents: the flux linkage state is derived anew from them.
    ///
    /// A magnet's flux follows its temperature, over seconds to minutes: the voltage `dψf/dt` that
    /// drift induces is far below the resistive drop (0.1 mV for 10 % over a minute on the built-in
    /// motor), so the currents hardly move while it happens. Keeping the flux linkages instead would
    /// turn a step of `ψf` into a current step of `Δψf / Ld`; a slow drift applied in small steps
    /// gives the same trajectory either way.
    ///
    /// ```
    /// use pmsm_model::dq::torque;
    /// use pmsm_model::frames::Dq;
    /// use pmsm_model::magnetics::SaturatingD;
    /// use pmsm_model::params::MotorParams;
    /// use pmsm_model::sim::{RotorMode, Simulator};
    /// let p = MotorParams::<f64>::chbeb2009();
    /// let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Locked);
    /// sim.set_currents_dq(Dq::new(0.0, 5.0));
    /// let before = sim.torque();
    /// sim.set_magnet_flux(0.9 * p.psi_f())?;
    /// assert!((sim.currents_dq().q - 5.0).abs() < 1e-12);
    /// assert!((sim.flux_dq().d - 0.9 * p.psi_f()).abs() < 1e-12);
    /// assert!((sim.torque() / before - 0.9).abs() < 1e-9);
    /// # Ok::<(), pmsm_model::FieldError>(())
    /// ```
    ///
    /// # Errors
    /// The magnetic model's refusal (`psi_f` not finite and positive, or a model without a magnet
    /// flux to change); the simulator is then unchanged.
    pub fn set_magnet_flux(&mut self, psi_f: T) -> Result<(), FieldError> {
        let magnetics = self.magnetics.with_magnet_flux(psi_f)?;
        let i = self.currents_dq();
        self.magnetics = magnetics;
        self.set_currents_dq(i);
        Ok(())
    }

    /// Sets the largest RK4 sub-step (s); non-positive or non-finite values are ignored.
    pub fn set_max_substep(&mut self, h: T) {
        if h.is_finite() && h > T::zero() {
            self.max_substep = h;
        }
    }

    /// Sets the rotor mode; `Locked` also zeroes the speed.
    pub fn set_mode(&mut self, mode: RotorMode) {
        self.mode = mode;
        if mode == RotorMode::Locked {
            self.x[2] = T::zero();
        }
    }

    /// Sets the load torque model.
    pub fn set_load(&mut self, load: Load<T>) {
        self.load = load;
    }

    /// Moves the rotor to electrical angle `theta`, keeping the dq currents.
    pub fn set_angle(&mut self, theta: T) {
        let i = self.currents_dq();
        self.x[3] = theta;
        self.set_currents_dq(i);
    }

    /// Sets the electrical speed `omega` (rad/s); ignored while `Locked`.
    pub fn set_speed(&mut self, omega: T) {
        if self.mode != RotorMode::Locked {
            self.x[2] = omega;
        }
    }

    /// Sets the dq currents (through the magnetic model's flux).
    pub fn set_currents_dq(&mut self, i: Dq<T>) {
        let rotation = Rotation::new(self.x[3]);
        let psi = rotation.inverse_park(self.magnetics.flux(i));
        self.x[0] = psi.alpha;
        self.x[1] = psi.beta;
        self.at = Evaluated::at(&self.magnetics, psi, rotation);
        self.turned = 0;
    }

    /// Resets the clock to `t`.
    pub fn set_time(&mut self, t: T) {
        self.time = t;
    }

    /// The motor parameters.
    pub fn params(&self) -> &MotorParams<T> {
        &self.params
    }
    /// The magnetic model.
    pub fn magnetics(&self) -> &M {
        &self.magnetics
    }
    /// The rotor mode.
    pub fn mode(&self) -> RotorMode {
        self.mode
    }
    /// Simulated time (s).
    pub fn time(&self) -> T {
        self.time
    }
    /// Electrical speed ω (rad/s).
    pub fn speed(&self) -> T {
        self.x[2]
    }
    /// Mechanical speed Ω (rad/s).
    pub fn speed_mech(&self) -> T {
        self.x[2] / self.params.np()
    }
    /// Electrical angle wrapped to `[0, 2π)`.
    pub fn angle(&self) -> T {
        wrap_2pi(self.x[3])
    }
    /// Electrical angle as integrated, without wrapping (counts turns).
    pub fn angle_unwrapped(&self) -> T {
        self.x[3]
    }
    /// Stator flux linkage in the stationary frame (Wb).
    pub fn flux_alpha_beta(&self) -> AlphaBeta<T> {
        AlphaBeta::new(self.x[0], self.x[1])
    }
    /// Stator flux linkage in the rotor frame (Wb).
    pub fn flux_dq(&self) -> Dq<T> {
        self.at.psi
    }
    /// dq currents (A).
    pub fn currents_dq(&self) -> Dq<T> {
        self.at.i
    }
    /// αβ currents (A).
    pub fn currents_alpha_beta(&self) -> AlphaBeta<T> {
        self.at.i_ab
    }
    /// Phase currents (A).
    pub fn currents(&self) -> Abc<T> {
        self.currents_alpha_beta().to_abc()
    }
    /// Electromagnetic torque (N m).
    pub fn torque(&self) -> T {
        dq::torque(&self.params, self.flux_dq(), self.currents_dq())
    }
    /// Field energy stored in the winding (J), from the magnetic model.
    pub fn magnetic_energy(&self) -> T {
        self.magnetics.energy(self.flux_dq())
    }
    /// The largest absolute phase current since the last call (A), then starts over.
    ///
    /// It is taken at the end of every interval of constant voltage: under PWM at every switching
    /// instant, where the ripple has its extremes, and at the end of every pulse. A current that
    /// peaks inside one interval (a winding shorted for longer than a quarter of an electrical
    /// period) is seen only at the interval's end.
    ///
    /// ```
    /// use pmsm_model::frames::Abc;
    /// use pmsm_model::magnetics::Linear;
    /// use pmsm_model::params::MotorParams;
    /// use pmsm_model::sim::{RotorMode, Simulator};
    /// let p = MotorParams::<f64>::chbeb2009();
    /// let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
    /// sim.step_voltages(Abc::new(20.0, -10.0, -10.0), 1e-3); // a pulse...
    /// sim.step_voltages(Abc::new(0.0, 0.0, 0.0), 40e-3); // ...that has decayed
    /// assert!(sim.currents().a < 0.01);
    /// assert!(sim.take_peak_current() > 2.0);
    /// assert_eq!(sim.take_peak_current(), 0.0);
    /// ```
    pub fn take_peak_current(&mut self) -> T {
        core::mem::replace(&mut self.peak_current, T::zero())
    }
    /// The raw state `[ψα, ψβ, ω, θ]`.
    pub fn state(&self) -> [T; 4] {
        self.x
    }

    /// The state now, to return to with [`Simulator::restore`].
    ///
    /// ```
    /// use pmsm_model::frames::Abc;
    /// use pmsm_model::magnetics::Linear;
    /// use pmsm_model::params::MotorParams;
    /// use pmsm_model::sim::{RotorMode, Simulator};
    /// let p = MotorParams::<f64>::chbeb2009();
    /// let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    /// let before = sim.snapshot();
    /// sim.step_voltages(Abc::new(20.0, -10.0, -10.0), 1e-3);
    /// sim.restore(&before);
    /// assert_eq!((sim.time(), sim.currents().a), (0.0, 0.0));
    /// ```
    pub fn snapshot(&self) -> Snapshot<T> {
        Snapshot {
            x: self.x,
            time: self.time,
            peak_current: self.peak_current,
            at: self.at,
            turned: self.turned,
        }
    }

    /// Returns to a state saved by [`Simulator::snapshot`] of this simulator (the settings — mode, load,
    /// phase resistances, sub-step — stay as they are now).
    pub fn restore(&mut self, saved: &Snapshot<T>) {
        let Snapshot { x, time, peak_current, at, turned } = *saved;
        (self.x, self.time, self.peak_current, self.at, self.turned) = (x, time, peak_current, at, turned);
    }

    /// The state's derivative at `x`, evaluated as `e`, under voltages `v`.
    #[inline]
    fn derivative(&self, x: &[T; 4], e: &Evaluated<T>, v: AlphaBeta<T>) -> [T; 4] {
        let domega = match self.mode {
            RotorMode::Free => {
                self.rotor.speed_derivative(dq::torque(&self.params, e.psi, e.i), x[2], &self.load)
            }
            RotorMode::Locked | RotorMode::FixedSpeed => T::zero(),
        };
        let drop = match self.phase_resistance {
            None => e.i_ab * self.params.rs(),
            Some(r) => {
                let i = e.i_ab.to_abc();
                Abc::new(r.a * i.a, r.b * i.b, r.c * i.c).to_alpha_beta()
            }
        };
        [v.alpha - drop.alpha, v.beta - drop.beta, domega, x[2]]
    }

    /// Applies phase-to-neutral voltages `v` (held constant) for `dt` seconds.
    pub fn step_voltages(&mut self, v: Abc<T>, dt: T) {
        if dt.is_nan() || dt <= T::zero() {
            return;
        }
        let v_ab = v.to_alpha_beta();
        let n = substeps(dt, self.max_substep);
        // `dt / 1` is `dt`: most intervals of a switching inverter are one sub-step, and their first
        // stage need not wait for a division.
        let h = if n == 1 { dt } else { dt / T::of(n as f64) };
        let mut x = self.x;
        let mut at = self.at;
        let mut turned = self.turned;
        for _ in 0..n {
            let (theta, rotation) = (x[3], at.rotation);
            let k1 = self.derivative(&x, &at, v_ab);
            let next =
                rk4_step_from(&k1, &mut Stages { sim: self, theta, rotation, v: v_ab }, self.time, &x, h);
            // The next sub-step's rotation is turned from this one's too, across intervals; a
            // `sin_cos` at the end of each interval lay on the critical path. A locked rotor's angle
            // does not move, and its rotation stays the one `Rotation::new` gave.
            let rotation = if next[3] == theta {
                rotation
            } else if turned >= RESYNC_SUBSTEPS {
                turned = 0;
                Rotation::new(next[3])
            } else {
                turned += 1;
                rotation.advanced(next[3] - theta)
            };
            at = Evaluated::at(&self.magnetics, AlphaBeta::new(next[0], next[1]), rotation);
            x = next;
        }
        self.x = x;
        self.at = at;
        self.turned = turned;
        self.time = self.time + dt;
        // Kept out of the integrator's stages: a side effect there stops the compiler inlining them.
        let i = self.currents();
        self.peak_current = self.peak_current.max(i.a.abs()).max(i.b.abs()).max(i.c.abs());
    }

    /// Applies the inverter switch state `s` from a DC link `vdc` for `dt` seconds.
    pub fn step_switch_state(&mut self, s: SwitchState, vdc: T, dt: T) {
        self.step_voltages(s.phase_voltages(vdc), dt);
    }

    /// Applies duties `duties` (in `[0, 1]`, clamped) through the inverter for `dt` seconds. The carrier
    /// runs free from `t = 0`, so a call may start and end anywhere within a carrier period.
    pub fn step_pwm(&mut self, duties: Abc<T>, inverter: &InverterParams<T>, mode: PwmMode, dt: T) {
        let vdc = inverter.dc_voltage();
        match mode {
            PwmMode::Averaged => {
                let td = inverter.dead_time() * inverter.pwm_frequency();
                self.step_voltages(averaged_phase_voltages(duties, vdc, td, self.currents()), dt);
            }
            PwmMode::Switching => {
                let period = inverter.pwm_period();
                let carrier = Carrier::new(period, inverter.dead_time());
                let end = self.time + dt;
                let tiny = period * T::of(1e-9);
                let mut segs = [(T::zero(), SwitchState::S000); 7];
                while end - self.time > tiny {
                    let mut k = (self.time / period).floor();
                    if (k + T::one()) * period - self.time <= tiny {
                        k = k + T::one();
                    }
                    let start = k * period;
                    let stop = (start + period).min(end);
                    let n = carrier.segments(start, self.time, stop, duties, self.currents(), &mut segs);
                    for &(seg_end, state) in &segs[..n] {
                        self.step_switch_state(state, vdc, seg_end - self.time);
                        self.time = seg_end;
                    }
                    self.time = stop;
                }
                self.time = end;
            }
        }
    }
}
