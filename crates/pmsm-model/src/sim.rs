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
use crate::frames::{Abc, AlphaBeta, Dq, Rotation, wrap_2pi};
use crate::integrate::{rk4_step, substeps};
use crate::inverter::{Carrier, PwmMode, SwitchState, averaged_phase_voltages};
use crate::magnetics::MagneticModel;
use crate::mechanics::{Load, speed_derivative};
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

/// A PMSM on a two-level inverter, integrated with fixed-step RK4.
#[derive(Debug, Clone)]
pub struct Simulator<T, M> {
    params: MotorParams<T>,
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
        Self {
            params,
            magnetics,
            mode,
            load: Load::none(),
            x: [psi0.d, psi0.q, T::zero(), T::zero()],
            time: T::zero(),
            max_substep: T::of(DEFAULT_MAX_SUBSTEP),
            peak_current: T::zero(),
            phase_resistance: None,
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
        let psi = self.magnetics.flux(i).to_alpha_beta(self.x[3]);
        self.x[0] = psi.alpha;
        self.x[1] = psi.beta;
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
        self.flux_alpha_beta().to_dq(self.x[3])
    }
    /// dq currents (A).
    pub fn currents_dq(&self) -> Dq<T> {
        self.magnetics.current(self.flux_dq())
    }
    /// αβ currents (A).
    pub fn currents_alpha_beta(&self) -> AlphaBeta<T> {
        self.currents_dq().to_alpha_beta(self.x[3])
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

    fn derivative(&self, x: &[T; 4], v: AlphaBeta<T>) -> [T; 4] {
        let rot = Rotation::new(x[3]);
        let psi = rot.park(AlphaBeta::new(x[0], x[1]));
        let i = self.magnetics.current(psi);
        let i_ab = rot.inverse_park(i);
        let domega = match self.mode {
            RotorMode::Free => {
                speed_derivative(&self.params, dq::torque(&self.params, psi, i), x[2], &self.load)
            }
            RotorMode::Locked | RotorMode::FixedSpeed => T::zero(),
        };
        let drop = match self.phase_resistance {
            None => i_ab * self.params.rs(),
            Some(r) => {
                let i = i_ab.to_abc();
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
        let h = dt / T::of(n as f64);
        let mut x = self.x;
        for _ in 0..n {
            x = rk4_step(&mut |_t, x: &[T; 4]| self.derivative(x, v_ab), self.time, &x, h);
        }
        self.x = x;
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
