//! Closed loop on the simulated Table III motor with the true angle (Vdc = 316 V, Ts = 500 µs,
//! fc = 5 kHz free-running carrier, duties applied from the sampling instant for one sample).
//!
//! Expected values follow from the model (Kt = 1.5 np ψf = 0.461 N m/A, J = 2.9e-3 kg m²,
//! f = 8.6e-4 N m s/rad) and the tuning (current loops: closed-loop pole p = e^{−ωc Ts} = e^{−0.5}).

use foc_controller::{CurrentInput, CurrentStrategy, FocConfig, FocController, FocInput, FocOutput};
use pmsm_model::frames::Dq;
use pmsm_model::magnetics::Linear;
use pmsm_model::mechanics::Load;
use pmsm_model::params::{InverterParams, MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sim::{RotorMode, Simulator};

const TS: f64 = 500e-6;
const NP: f64 = 5.0;
const VDC: f64 = 316.0;

fn rpm(n: f64) -> f64 {
    n / 60.0 * core::f64::consts::TAU * NP
}

fn to_rpm(omega: f64) -> f64 {
    omega * 60.0 / (core::f64::consts::TAU * NP)
}

struct Rig {
    foc: FocController<f64>,
    sim: Simulator<f64, Linear<f64>>,
    inverter: InverterParams<f64>,
    mode: pmsm_model::inverter::PwmMode,
}

impl Rig {
    fn new(strategy: CurrentStrategy, rotor: RotorMode, mode: pmsm_model::inverter::PwmMode) -> Self {
        let p = MotorParams::chbeb2009();
        Self {
            foc: FocController::new(FocConfig::chbeb2009().with_strategy(strategy)).unwrap(),
            sim: Simulator::new(p, Linear::new(&p), rotor),
            inverter: InverterParams::chbeb2009(),
            mode,
        }
    }

    fn speed_sample(&mut self, speed_ref: f64) -> FocOutput<f64> {
        let s = &self.sim;
        let input = FocInput {
            i_ab: s.currents().to_alpha_beta(),
            theta: s.angle(),
            omega: s.speed(),
            speed_ref,
            dc_voltage: VDC,
            v_injection: Default::default(),
        };
        let out = self.foc.step(input).unwrap();
        self.sim.step_pwm(out.duties().unwrap(), &self.inverter, self.mode, TS);
        out
    }

    fn current_sample(&mut self, i_dq_ref: Dq<f64>) -> FocOutput<f64> {
        let s = &self.sim;
        let input = CurrentInput {
            i_ab: s.currents().to_alpha_beta(),
            theta: s.angle(),
            omega: s.speed(),
            i_dq_ref,
            dc_voltage: VDC,
            v_injection: Default::default(),
        };
        let out = self.foc.step_current(input).unwrap();
        self.sim.step_pwm(out.duties().unwrap(), &self.inverter, self.mode, TS);
        out
    }
}

/// iq step to rated current: the sampled response follows the designed first order
/// `iq_k = 7.16 (1 − p^k)`, p = e^{−0.5}, which is within 2 % from k = 8 (4 ms); id stays at 0.
fn iq_step(rotor: RotorMode, theta0: f64, omega: f64, tol: f64) {
    let mut rig = Rig::new(CurrentStrategy::ZeroD, rotor, pmsm_model::inverter::PwmMode::Switching);
    rig.sim.set_angle(theta0);
    rig.sim.set_speed(omega);
    let iq = TABLE_III.rated_current();
    let p = (-0.5_f64).exp();
    let (mut dev, mut id_max, mut settled) = (0.0_f64, 0.0_f64, 0);
    for k in 0..30 {
        let i = rig.sim.currents_dq();
        let closed = iq * (1.0 - p.powi(k));
        dev = dev.max((i.q - closed).abs());
        id_max = id_max.max(i.d.abs());
        if (i.q - iq).abs() > 0.02 * iq {
            settled = k + 1;
        }
        assert!((i.q - closed).abs() < tol * iq, "k = {k}: iq {} vs {closed}", i.q);
        if k >= 10 {
            assert!((i.q - iq).abs() < 0.02 * iq, "k = {k}: iq {} not within 2 %", i.q);
        }
        assert!(i.d.abs() < 0.02 * iq, "k = {k}: id {}", i.d);
        rig.current_sample(Dq::new(0.0, iq));
    }
    println!(
        "iq step at {:.0} rpm: max deviation from 7.16 (1 − p^k) {dev:.3} A, max |id| {id_max:.3} A, \
         within 2 % from {:.1} ms",
        to_rpm(omega),
        settled as f64 * TS * 1e3
    );
}

#[test]
fn iq_step_at_standstill_matches_the_design() {
    // Locked rotor: the plant is exactly the discretised R-L axis the tuning assumed.
    iq_step(RotorMode::Locked, 1.0, 0.0, 0.002);
}

#[test]
fn iq_step_at_2000_rpm_is_decoupled() {
    // At speed the cross-coupling and back-EMF are cancelled by the feedforward and the hold
    // compensation; what is left is the sampled-data mismatch, a few % of the step.
    iq_step(RotorMode::FixedSpeed, 0.3, rpm(2000.0), 0.05);
}

/// Runs the speed loop for `seconds` and returns the speeds (rpm) at each sample.
fn run_speed(rig: &mut Rig, speed_ref: f64, seconds: f64) -> Vec<f64> {
    let n = (seconds / TS).round() as usize;
    (0..n)
        .map(|_| {
            rig.speed_sample(speed_ref);
            to_rpm(rig.sim.speed())
        })
        .collect()
}

#[test]
fn speed_step_to_1000_rpm_then_rated_load() {
    let mut rig = Rig::new(CurrentStrategy::ZeroD, RotorMode::Free, pmsm_model::inverter::PwmMode::Averaged);
    let target = rpm(1000.0);
    let n = run_speed(&mut rig, target, 0.3);

    // Acceleration at the current limit: Kt Im / J = 0.461 · 15 / 2.9e-3 = 2384 rad/s² mechanical, so
    // 90 % of 1000 rpm (94.2 rad/s) cannot come before 39.5 ms. The back-calculation anti-windup
    // leaves the limit once the proportional term starts falling (at about half the error), which
    // costs ~8 ms against the bound and buys a step without overshoot.
    let t90 = n.iter().position(|&x| x >= 900.0).unwrap() as f64 * TS;
    assert!((0.0395..0.0395 * 1.25).contains(&t90), "t90 = {t90}");
    let overshoot = n.iter().cloned().fold(0.0, f64::max) - 1000.0;
    let settle = n.iter().rposition(|&x| (x - 1000.0).abs() > 10.0).unwrap() as f64 * TS;
    println!(
        "speed step: t90 {:.1} ms, overshoot {overshoot:.1} rpm, 1 % settling {:.1} ms",
        t90 * 1e3,
        settle * 1e3
    );
    assert!(overshoot < 1.0, "overshoot {overshoot} rpm");
    // No steady error (integral action): the last 50 ms stay within 0.1 rpm.
    assert!(n[n.len() - 100..].iter().all(|&x| (x - 1000.0).abs() < 0.1), "end {}", n[n.len() - 1]);

    // Rated load step: 3.3 N m. The steady q current is (3.3 + f Ω)/Kt = (3.3 + 0.090)/0.461 = 7.35 A.
    rig.sim.set_load(Load::constant(TABLE_III.rated_torque));
    let n = run_speed(&mut rig, target, 0.3);
    let dip = 1000.0 - n.iter().cloned().fold(f64::INFINITY, f64::min);
    let recover = n.iter().rposition(|&x| (x - 1000.0).abs() > 10.0).unwrap() as f64 * TS;
    println!("load step: dip {dip:.1} rpm, back within 1 % after {:.1} ms", recover * 1e3);
    assert!((5.0..100.0).contains(&dip), "dip {dip} rpm");
    assert!(n[n.len() - 100..].iter().all(|&x| (x - 1000.0).abs() < 0.1), "end {}", n[n.len() - 1]);
    let iq = rig.sim.currents_dq().q;
    let expected =
        (TABLE_III.rated_torque + TABLE_III.friction * rpm(1000.0) / NP) / TABLE_III.torque_constant;
    assert!((iq - expected).abs() < 0.01 * expected, "iq {iq} vs {expected}");
}

/// Drives the free rotor to 4000 rpm against a load of 3.3 N m − f Ω = 2.94 N m, so that the motor
/// must deliver its rated 3.3 N m there; returns the last sample's output with the torque and the
/// current averaged over that sample (20 points).
fn at_4000_rpm_rated_torque(strategy: CurrentStrategy) -> (FocOutput<f64>, f64, Dq<f64>) {
    let mut rig = Rig::new(strategy, RotorMode::Free, pmsm_model::inverter::PwmMode::Averaged);
    let friction = TABLE_III.friction * rpm(4000.0) / NP;
    rig.sim.set_load(Load::constant(TABLE_III.rated_torque - friction));
    let n = run_speed(&mut rig, rpm(4000.0), 1.0);
    assert!(n[n.len() - 100..].iter().all(|&x| (x - 4000.0).abs() < 1.0), "end {} rpm", n[n.len() - 1]);
    let s = &rig.sim;
    let input = FocInput {
        i_ab: s.currents().to_alpha_beta(),
        theta: s.angle(),
        omega: s.speed(),
        speed_ref: rpm(4000.0),
        dc_voltage: VDC,
        v_injection: Default::default(),
    };
    let out = rig.foc.step(input).unwrap();
    let (mut torque, mut mean) = (0.0, Dq::new(0.0, 0.0));
    for _ in 0..20 {
        rig.sim.step_pwm(out.duties().unwrap(), &rig.inverter, rig.mode, TS / 20.0);
        torque += rig.sim.torque() / 20.0;
        mean = mean + rig.sim.currents_dq() * (1.0 / 20.0);
    }
    println!(
        "4000 rpm {strategy:?}: mean torque {torque:.3} N m, |v| {:.1} V of {:.1} V, sampled i ({:.2}, {:.2}) A, \
         mean i ({:.2}, {:.2}) A",
        out.v_ab.unwrap().norm(),
        rig.foc.current_controller().voltage_limit(),
        out.i_dq.d,
        out.i_dq.q,
        mean.d,
        mean.q
    );
    (out, torque, mean)
}

/// 4000 rpm at rated torque. In steady state the mean torque must equal load plus friction, 3.3 N m
/// (checked over a sample: at 60° per sample the torque ripples within it). The model's voltage
/// budget: a mean current of (0, 7.16) A would need 179.4 V of mean voltage, 187.9 V of command after
/// the hold loss, above the 182.4 V circle; but the loop regulates the *sampled* current, whose mean
/// over the hold has id ≈ −1 A, which lowers the demand below the limit. MTPA (id < 0 by design)
/// needs less voltage than id = 0 for the same torque.
#[test]
fn reaches_4000_rpm_at_rated_torque() {
    let (zero, zero_torque, _) = at_4000_rpm_rated_torque(CurrentStrategy::ZeroD);
    let (mtpa, mtpa_torque, _) = at_4000_rpm_rated_torque(CurrentStrategy::Mtpa);
    for t in [zero_torque, mtpa_torque] {
        assert!((t - TABLE_III.rated_torque).abs() < 0.01 * TABLE_III.rated_torque, "torque {t}");
    }
    assert!(!zero.voltage_limited && !mtpa.voltage_limited);
    assert!(mtpa.v_ab.unwrap().norm() < zero.v_ab.unwrap().norm() - 5.0);
}

/// Torque per ampere at 15 A, locked rotor: id = 0 gives Kt · 15 = 6.915 N m; MTPA (id = −5.58 A,
/// iq = 13.92 A) gives 1.5 np (ψf iq + (Ld − Lq) id iq) = 7.648 N m, 10.6 % more.
#[test]
fn mtpa_gives_more_torque_per_ampere_on_the_motor() {
    let torque_at = |strategy| {
        let mut rig = Rig::new(strategy, RotorMode::Locked, pmsm_model::inverter::PwmMode::Averaged);
        rig.sim.set_angle(0.4);
        let r = *rig.foc.speed_controller().reference();
        for _ in 0..60 {
            rig.current_sample(r.dq(15.0));
        }
        let i = rig.sim.currents_dq();
        assert!((i.d.hypot(i.q) - 15.0).abs() < 0.01, "|i| = {}", i.d.hypot(i.q));
        rig.sim.torque()
    };
    let (zero, mtpa) = (torque_at(CurrentStrategy::ZeroD), torque_at(CurrentStrategy::Mtpa));
    let kt = TABLE_III.torque_constant;
    println!("15 A: id = 0 {zero:.3} N m, MTPA {mtpa:.3} N m");
    assert!((zero - kt * 15.0).abs() < 0.005 * kt * 15.0);
    let p = MotorParams::<f64>::chbeb2009();
    // The textbook form of the MTPA current (the library uses the cancellation-free one).
    let dl = p.lq() - p.ld();
    let id = (p.psi_f() - (p.psi_f().powi(2) + 8.0 * dl * dl * 225.0).sqrt()) / (4.0 * dl);
    let iq = (225.0 - id * id).sqrt();
    let expected = 1.5 * p.np() * (p.psi_f() * iq + (p.ld() - p.lq()) * id * iq);
    assert!((mtpa - expected).abs() < 0.005 * expected, "{mtpa} vs {expected}");
    assert!(mtpa / zero > 1.10);
}

#[test]
fn hand_over_from_current_to_speed_control_is_bumpless() {
    let mut rig = Rig::new(CurrentStrategy::ZeroD, RotorMode::Free, pmsm_model::inverter::PwmMode::Averaged);
    for _ in 0..100 {
        rig.current_sample(Dq::new(0.0, 3.0));
    }
    // The speed loop takes over at the speed reached, with its integrator preset to 3 A.
    let out = rig.speed_sample(rig.sim.speed());
    assert!((out.i_dq_ref.q - 3.0).abs() < 1e-9, "{}", out.i_dq_ref.q);
}

/// The f32 controller on the same plant: the iq step still follows the design to 0.5 %.
#[test]
fn f32_controller_tracks_like_f64() {
    let p = MotorParams::chbeb2009();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
    sim.set_angle(2.0);
    let mut foc = FocController::new(FocConfig::<f32>::chbeb2009()).unwrap();
    let inverter = InverterParams::chbeb2009();
    let iq = TABLE_III.rated_current();
    let pole = (-0.5_f64).exp();
    for k in 0..30 {
        let i = sim.currents_dq();
        assert!((i.q - iq * (1.0 - pole.powi(k))).abs() < 0.005 * iq, "k = {k}: {}", i.q);
        let ab = sim.currents().to_alpha_beta();
        let input = CurrentInput {
            i_ab: pmsm_model::frames::AlphaBeta::new(ab.alpha as f32, ab.beta as f32),
            theta: sim.angle() as f32,
            omega: 0.0,
            i_dq_ref: Dq::new(0.0, iq as f32),
            dc_voltage: VDC as f32,
            v_injection: Default::default(),
        };
        let d = foc.step_current(input).unwrap().duties().unwrap();
        let d = pmsm_model::frames::Abc::new(f64::from(d.a), f64::from(d.b), f64::from(d.c));
        sim.step_pwm(d, &inverter, pmsm_model::inverter::PwmMode::Averaged, TS);
    }
}
