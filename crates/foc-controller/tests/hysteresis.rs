//! The hysteresis current controller on the simulated Table III motor (linear magnetics, Vdc = 316 V,
//! Ts = 500 µs, band h = 0.5 A, comparators ticked every 1 µs, each state applied to the plant for
//! the tick): an iq step to 5 A at standstill and at 1000 rpm, the band the current really stays in,
//! the switching frequency, the applied voltage an observer gets, and the typed errors.
//!
//! The closed forms used below, for a phase current `i_k` and its reference `i*_k`, `e_k = i*_k − i_k`:
//!
//! - **Rise time.** At id ≈ 0 the q axis obeys `Lq diq/dt = vq − R iq − ω ψf`. No inverter state is
//!   longer than `Va = 2 Vdc/3`, so `iq` reaches 90 % of `I` no sooner than
//!   `t(v) = −(Lq/R) ln(1 − 0.9 I R/(v − ω ψf))` at `v = Va`. While the errors are outside their bands
//!   the comparators pick the active vector of the error's sign pattern, the one within 30° of the q
//!   axis, so at least `Va cos 30° = Vdc/√3` acts along q: `t(Vdc/√3)` is the latest, reached when q
//!   lies midway between two vectors and they alternate (a tick later at most: the rise is seen at
//!   the first tick after it).
//! - **Tick slip.** Between ticks an error moves by at most `δ = dt (S_i + ω I)`, with
//!   `S_i = (Va + R Im + ω |ψ|)/Ld` the fastest a phase current can change (the smallest inductance of
//!   the salient winding is Ld) and `ω I` how fast the reference turns.
//! - **Switching-frequency ceiling.** Between a turn-on and the next turn-off of leg k, `e_k` goes
//!   from above `h/2` to below `−h/2`, so an on-off cycle lasts at least `2h/(S_i + ω I)`:
//!   `f ≤ (S_i + ω I)/(2h)`.
//! - **Switching-frequency estimate.** Away from standstill the comparators settle into a pattern like
//!   SVPWM's — zero vector, two adjacent active vectors, the other zero vector — in which each leg
//!   switches once per half cycle. During the zero vector the error crosses the band (a distance Δ)
//!   at the speed `Vm/L` set by the voltage the motor needs, `Vm = |v_dq|`; during the active ones at
//!   `|v_a − v_m|/L`. So `f ≈ 1/(2 Δ L (1/Vm + 1/|v_a − v_m|))`, bracketed by Δ from `h` (one phase
//!   crosses its band) to `4E/√3` (across the corners of the hexagon `|e_k| ≤ E` of the band held,
//!   `E = h + δ`), L from Ld to Lq and `|v_a − v_m|` from `Va cos 30° − Vm` to `Va + Vm`.

use foc_controller::seams::{CurrentControlError, ErrorKind};
use foc_controller::{
    Actuation, CurrentControl, CurrentSample, FocConfig, FocController, FocInput, HysteresisConfig,
    HysteresisController, InputError,
};
use pmsm_model::frames::{Abc, AlphaBeta, Dq, Rotation};
use pmsm_model::inverter::SwitchState;
use pmsm_model::magnetics::Linear;
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};

const VDC: f64 = 316.0;
const TS: f64 = 500e-6;
const H: f64 = 0.5;
const DT: f64 = 1e-6;
const IQ: f64 = 5.0;
const IM: f64 = 15.0;
const NP: f64 = 5.0;
const SQRT_3: f64 = 1.732_050_807_568_877_2;
/// The longest voltage vector of the inverter (V).
const VA: f64 = 2.0 * VDC / 3.0;

fn rpm(n: f64) -> f64 {
    n / 60.0 * core::f64::consts::TAU * NP
}

fn hysteresis() -> HysteresisController<f64> {
    HysteresisController::new(HysteresisConfig { band: H, max_current: IM }).unwrap()
}

fn motor() -> MotorParams<f64> {
    MotorParams::chbeb2009()
}

/// What the controller is given at a sample, measured on the plant.
fn measured(sim: &Simulator<f64, Linear<f64>>, i_dq_ref: Dq<f64>, dc_voltage: f64) -> CurrentSample<f64> {
    CurrentSample {
        i_ab: sim.currents_alpha_beta(),
        theta: sim.angle(),
        omega: sim.speed(),
        i_dq_ref,
        dc_voltage,
        v_injection: Default::default(),
    }
}

/// An operating point: electrical speed (rad/s, 0 = locked rotor), the q current stepped to (A) and
/// the tick (s).
#[derive(Debug, Clone, Copy)]
struct Case {
    omega: f64,
    iq: f64,
    dt: f64,
}

const MAIN: Case = Case { omega: 0.0, iq: IQ, dt: DT };

impl Case {
    fn at_rpm(n: f64) -> Self {
        Self { omega: rpm(n), ..MAIN }
    }
}

/// The closed forms of the module docs for a case.
struct Expected {
    rise_min: f64,
    rise_max: f64,
    /// Largest phase error: the band `h` plus the tick slip.
    band: f64,
    f_min: f64,
    f_max_estimate: f64,
    f_ceiling: f64,
}

impl Expected {
    fn at(c: Case) -> Self {
        let p = motor();
        let (r, ld, lq, psi) = (p.rs(), p.ld(), p.lq(), p.psi_f());
        let (omega, iq) = (c.omega, c.iq);
        let emf = omega * psi;
        let rise = |v: f64| -(lq / r) * (1.0 - 0.9 * iq * r / (v - emf)).ln();
        let flux = Dq::new(psi, lq * iq).norm();
        let slope = (VA + r * IM + omega * flux) / ld + omega * iq;
        let band = H + c.dt * slope;
        // The voltage the motor needs in steady state at (0, iq).
        let vm = Dq::new(-omega * lq * iq, r * iq + emf).norm();
        let f = |delta: f64, l: f64, va_rel: f64| 1.0 / (2.0 * delta * l * (1.0 / vm + 1.0 / va_rel));
        Self {
            rise_min: rise(VA),
            rise_max: rise(VDC / SQRT_3) + c.dt,
            band,
            f_min: f(4.0 * band / SQRT_3, lq, VDC / SQRT_3 - vm),
            f_max_estimate: f(H, ld, VA + vm),
            f_ceiling: slope / (2.0 * H),
        }
    }
}

/// What an iq step showed.
#[derive(Debug)]
struct Response {
    /// First tick at which iq reached 90 % of the step (s after the step).
    rise: f64,
    /// Largest |i*_k − i_k| over the phases once settled (A), the reference at the true angle.
    max_phase_error: f64,
    /// Largest |i*_dq − i_dq| once settled (A).
    max_dq_error: f64,
    /// Mean iq − i*q once settled (A).
    mean_iq_error: f64,
    /// Mean switching frequency per leg once settled (Hz).
    frequency: f64,
}

/// Steps iq from 0 to `c.iq` at `theta0` on a locked rotor (`c.omega = 0`) or at a fixed speed,
/// through `FocController::step_current` and `tick`, and measures from 2 ms (4 samples) after the
/// step to 30 ms.
fn iq_step(c: Case, theta0: f64) -> Response {
    let p = motor();
    let mode = if c.omega == 0.0 { RotorMode::Locked } else { RotorMode::FixedSpeed };
    let mut sim = Simulator::new(p, Linear::new(&p), mode);
    sim.set_angle(theta0);
    sim.set_speed(c.omega);
    let mut foc = FocController::with_current_controller(FocConfig::chbeb2009(), hysteresis()).unwrap();
    let reference = Dq::new(0.0, c.iq);
    let ticks = (TS / c.dt).round() as usize;
    let (settled, samples) = (4, 60);
    let (mut t, mut rise) = (0.0, None);
    let (mut max_phase_error, mut max_dq_error, mut sum_iq_error, mut n) = (0.0_f64, 0.0_f64, 0.0, 0.0);
    let mut transitions_at_settled = 0;
    for k in 0..samples {
        let out = foc.step_current(measured(&sim, reference, VDC)).unwrap();
        assert_eq!(
            (out.actuation, out.v_ab, out.v_dq, out.duties()),
            (Actuation::Switching, None, None, None)
        );
        // The step outruns the current; once settled it is within the band at every sample.
        assert!(if k == 0 { out.voltage_limited } else { k < settled || !out.voltage_limited }, "sample {k}");
        if k == settled {
            transitions_at_settled = foc.current_controller().transitions();
        }
        for _ in 0..ticks {
            let i = sim.currents();
            let i_dq = sim.currents_dq();
            if rise.is_none() && i_dq.q >= 0.9 * c.iq {
                rise = Some(t);
            }
            if k >= settled {
                let wanted = Rotation::new(sim.angle()).inverse_park(reference).to_abc();
                let e = wanted - i;
                max_phase_error = max_phase_error.max(e.a.abs()).max(e.b.abs()).max(e.c.abs());
                max_dq_error = max_dq_error.max((reference - i_dq).norm());
                sum_iq_error += i_dq.q - c.iq;
                n += 1.0;
            }
            let state = foc.tick(i, c.dt).unwrap().expect("sampled");
            sim.step_switch_state(state, VDC, c.dt);
            t += c.dt;
        }
    }
    let transitions = foc.current_controller().transitions() - transitions_at_settled;
    let elapsed = f64::from(samples - settled) * TS;
    Response {
        rise: rise.expect("iq rose to 90 %"),
        max_phase_error,
        max_dq_error,
        mean_iq_error: sum_iq_error / n,
        frequency: transitions as f64 / (6.0 * elapsed),
    }
}

fn to_rpm(omega: f64) -> f64 {
    omega * 60.0 / (core::f64::consts::TAU * NP)
}

/// Runs the step at twelve rotor angles across one sector (the inverter's symmetry repeats every
/// 60°), prints and checks each response against the closed forms.
fn step_at_angles(c: Case) -> Vec<Response> {
    let x = Expected::at(c);
    println!(
        "{:.0} rpm: rise in [{:.1}, {:.1}] µs, band ±{:.3} A, f in [{:.0}, {:.0}] Hz (ceiling {:.0} Hz)",
        to_rpm(c.omega),
        x.rise_min * 1e6,
        x.rise_max * 1e6,
        x.band,
        x.f_min,
        x.f_max_estimate,
        x.f_ceiling
    );
    (0..12)
        .map(|j| {
            let theta0 = f64::from(j) * core::f64::consts::PI / 36.0; // 0° to 55° in steps of 5°
            let r = iq_step(c, theta0);
            println!(
                "  θ0 {:3.0}°: rise {:.1} µs, max |e_k| {:.3} A = {:.3} h, max |e_dq| {:.3} A, \
                 mean iq error {:+.4} A, f {:.0} Hz",
                theta0.to_degrees(),
                r.rise * 1e6,
                r.max_phase_error,
                r.max_phase_error / H,
                r.max_dq_error,
                r.mean_iq_error,
                r.frequency
            );
            assert!((x.rise_min..=x.rise_max).contains(&r.rise), "θ0 {theta0}: rise {} s", r.rise);
            // Every phase stays within ±(h + δ): twice the comparator's ±h/2, as the interaction of
            // the three comparators allows; the dq error within the hexagon's corner radius.
            assert!(r.max_phase_error <= x.band, "θ0 {theta0}: {} A", r.max_phase_error);
            assert!(r.max_dq_error <= 2.0 * x.band / SQRT_3, "θ0 {theta0}: {} A", r.max_dq_error);
            // The ripple is not symmetric about the reference (a slow drift one way under the zero
            // vector, a fast return under an active one), so the mean sits a little off it.
            assert!(r.mean_iq_error.abs() < 0.25 * H, "θ0 {theta0}: mean error {} A", r.mean_iq_error);
            assert!(r.frequency >= x.f_min && r.frequency <= x.f_ceiling, "θ0 {theta0}: {} Hz", r.frequency);
            r
        })
        .collect()
}

#[test]
fn iq_step_at_standstill_is_held_within_the_band() {
    let x = Expected::at(MAIN);
    let runs = step_at_angles(MAIN);
    // The band is really used: somewhere the error goes well past the comparator's h/2.
    assert!(runs.iter().any(|r| r.max_phase_error > 0.9 * H));
    // At standstill the motor needs only the resistive drop, the zero vectors last long, and at some
    // angles the error then circles the band through all six active vectors in a burst: the
    // frequency is not the SVPWM-like estimate's.
    assert!(runs.iter().any(|r| r.frequency > x.f_max_estimate));
}

#[test]
fn iq_step_at_1000_rpm_is_held_within_the_band() {
    let case = Case::at_rpm(1000.0);
    let x = Expected::at(case);
    // Away from standstill the SVPWM-like pattern of the estimate holds.
    for r in step_at_angles(case) {
        assert!(r.frequency <= x.f_max_estimate, "{} Hz above {} Hz", r.frequency, x.f_max_estimate);
        assert!(r.max_phase_error > 0.9 * H);
    }
}

/// The band across the operating range: 2 to 10 A, standstill to 3000 rpm, ticks of 1 µs, and of
/// 10 µs at 5 A, each at six angles of a sector. The largest phase error stays within `h + δ`.
#[test]
fn band_holds_across_the_operating_range() {
    let mut cases = Vec::new();
    for iq in [2.0, 5.0, 10.0] {
        for n in [0.0, 250.0, 1000.0, 2000.0, 3000.0] {
            cases.push(Case { omega: rpm(n), iq, dt: DT });
        }
    }
    cases.push(Case { dt: 10e-6, ..MAIN });
    cases.push(Case { dt: 10e-6, ..Case::at_rpm(1000.0) });
    for c in cases {
        let x = Expected::at(c);
        let runs: Vec<Response> =
            (0..6).map(|j| iq_step(c, f64::from(j) * core::f64::consts::PI / 18.0)).collect();
        let worst = runs.iter().map(|r| r.max_phase_error).fold(0.0, f64::max);
        let f_lo = runs.iter().map(|r| r.frequency).fold(f64::INFINITY, f64::min);
        let f_hi = runs.iter().map(|r| r.frequency).fold(0.0, f64::max);
        println!(
            "{:4.0} rpm, {:2.0} A, tick {:2.0} µs: max |e_k| {:.3} h (bound {:.3} h), f {f_lo:.0}–{f_hi:.0} Hz",
            to_rpm(c.omega),
            c.iq,
            c.dt * 1e6,
            worst / H,
            x.band / H
        );
        assert!(worst <= x.band, "{c:?}: {worst} A");
        assert!(f_hi <= x.f_ceiling, "{c:?}: {f_hi} Hz");
    }
}

/// One sample at 1000 rpm with holds of varying length: the controller's mean applied voltage equals
/// (a) the mean of the states' voltages computed from the switch bits by hand, and (b) what the
/// plant received, from its flux balance `∫v dt = Δψ + R ∫i dt`.
#[test]
fn applied_voltage_is_the_mean_of_the_states() {
    let p = motor();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::FixedSpeed);
    sim.set_speed(rpm(1000.0));
    sim.set_currents_dq(Dq::new(0.0, IQ));
    let mut c = hysteresis();
    assert_eq!(c.applied_voltage(), None);
    let holds: [f64; 4] = [1e-6, 2.5e-6, 7e-6, 4e-6];
    for sample in 0..3 {
        let s = measured(&sim, Dq::new(0.0, IQ), VDC);
        c.sample(&s).unwrap();
        assert_eq!(c.applied_voltage(), None, "the mean restarts at each sample");
        let psi0 = sim.flux_alpha_beta();
        let (mut by_hand, mut t, mut r_i_dt) = (AlphaBeta::new(0.0, 0.0), 0.0, AlphaBeta::new(0.0, 0.0));
        let mut k = 0;
        while t < TS - 1e-12 {
            let hold = holds[k % holds.len()].min(TS - t);
            let i0 = sim.currents_alpha_beta();
            let state = c.tick(sim.currents(), hold).unwrap().unwrap();
            let bit = |leg: usize| if state.leg(leg) { 1.0 } else { 0.0 };
            let (c1, c2, c3) = (bit(0), bit(1), bit(2));
            // Star winding, floating neutral, amplitude-invariant Clarke, by hand.
            let v = AlphaBeta::new(VDC * (2.0 * c1 - c2 - c3) / 3.0, VDC * (c2 - c3) / SQRT_3);
            by_hand = by_hand + v * hold;
            sim.step_switch_state(state, VDC, hold);
            // Trapezoid over a hold of a few µs: the current is all but linear within it.
            r_i_dt = r_i_dt + (i0 + sim.currents_alpha_beta()) * (0.5 * p.rs() * hold);
            t += hold;
            k += 1;
        }
        let got = c.applied_voltage().unwrap();
        let by_hand = by_hand * (1.0 / t);
        let from_plant = (sim.flux_alpha_beta() - psi0 + r_i_dt) * (1.0 / t);
        println!(
            "sample {sample}: applied ({:.4}, {:.4}) V, by hand ({:.4}, {:.4}) V, from the plant's flux \
             ({:.4}, {:.4}) V",
            got.alpha, got.beta, by_hand.alpha, by_hand.beta, from_plant.alpha, from_plant.beta
        );
        assert!((got - by_hand).norm() < 1e-9, "{got:?} vs {by_hand:?}");
        assert!((got - from_plant).norm() < 1e-3, "{got:?} vs {from_plant:?}");
        // The mean is what keeps 5 A at 1000 rpm: |v| ≈ 44 V.
        assert!((20.0..70.0).contains(&got.norm()), "{} V", got.norm());
    }
}

/// The speed loop on top of the hysteresis controller: a free rotor to 1000 rpm (2 µs ticks).
#[test]
fn speed_loop_runs_on_the_hysteresis_controller() {
    let p = motor();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    let mut foc = FocController::with_current_controller(FocConfig::chbeb2009(), hysteresis()).unwrap();
    let target = rpm(1000.0);
    let dt = 2e-6;
    let mut speeds = Vec::new();
    for _ in 0..400 {
        let input = FocInput {
            i_ab: sim.currents_alpha_beta(),
            theta: sim.angle(),
            omega: sim.speed(),
            speed_ref: target,
            dc_voltage: VDC,
            v_injection: Default::default(),
        };
        let out = foc.step(input).unwrap();
        assert!(out.v_ab.is_none() && out.i_dq_ref.q.abs() <= IM);
        for _ in 0..250 {
            let state = foc.tick(sim.currents(), dt).unwrap().unwrap();
            sim.step_switch_state(state, VDC, dt);
        }
        assert!(foc.applied_voltage().is_some());
        speeds.push(sim.speed());
    }
    let end = &speeds[speeds.len() - 40..];
    println!(
        "speed loop on hysteresis: {:.2} rpm after 0.2 s",
        sim.speed_mech() * 60.0 / core::f64::consts::TAU
    );
    assert!(end.iter().all(|w| (w - target).abs() < 0.01 * target), "{:?}", end.last());
}

/// At 1000 rpm with 5 A the motor needs 43.9 V; from a 60 V link the inverter's longest vector is
/// 40 V: the current cannot be held, and the commands say so.
#[test]
fn a_dc_link_too_low_is_reported() {
    let vdc = 60.0;
    let p = motor();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::FixedSpeed);
    sim.set_speed(rpm(1000.0));
    let mut c = hysteresis();
    let mut limited = 0;
    for _ in 0..40 {
        let s = measured(&sim, Dq::new(0.0, IQ), vdc);
        limited += usize::from(c.sample(&s).unwrap().voltage_limited);
        for _ in 0..500 {
            let state = c.tick(sim.currents(), DT).unwrap().unwrap();
            sim.step_switch_state(state, vdc, DT);
        }
    }
    println!("60 V link: {limited} of 40 samples voltage-limited, iq {:.2} A", sim.currents_dq().q);
    assert!(limited > 30, "{limited}");
}

#[test]
fn invalid_settings_are_named() {
    let err = |band: f64, max_current: f64| {
        let e = HysteresisController::new(HysteresisConfig { band, max_current }).unwrap_err();
        (e.field.to_string(), e.value)
    };
    assert_eq!(err(0.0, IM), ("band".into(), 0.0));
    assert_eq!(err(-0.1, IM), ("band".into(), -0.1));
    assert_eq!(err(f64::NAN, IM).0, "band");
    assert_eq!(err(H, 0.0), ("max_current".into(), 0.0));
    assert_eq!(err(H, f64::INFINITY).0, "max_current");
    assert!(HysteresisController::new(HysteresisConfig { band: 0.5_f32, max_current: 15.0 }).is_ok());
}

#[test]
fn invalid_inputs_are_typed_errors_and_leave_the_state_untouched() {
    let mut c = hysteresis();
    // Before any sample: no decision, no voltage.
    assert_eq!(c.tick(Abc::new(0.0, 0.0, 0.0), DT), Ok(None));
    assert_eq!(c.applied_voltage(), None);
    let good = CurrentSample {
        i_ab: AlphaBeta::new(1.0, -2.0),
        theta: 0.4,
        omega: 300.0,
        i_dq_ref: Dq::new(0.0, IQ),
        dc_voltage: VDC,
        v_injection: Default::default(),
    };
    c.sample(&good).unwrap();
    c.tick(Abc::new(1.0, 0.5, -1.5), DT).unwrap();
    let before = c;
    let bad_samples = [
        ("i_alpha", CurrentSample { i_ab: AlphaBeta::new(f64::NAN, 0.0), ..good }),
        ("i_beta", CurrentSample { i_ab: AlphaBeta::new(0.0, f64::INFINITY), ..good }),
        ("theta", CurrentSample { theta: f64::NAN, ..good }),
        ("omega", CurrentSample { omega: f64::NEG_INFINITY, ..good }),
        ("dc_voltage", CurrentSample { dc_voltage: 0.0, ..good }),
        ("dc_voltage", CurrentSample { dc_voltage: -VDC, ..good }),
        ("dc_voltage", CurrentSample { dc_voltage: f64::NAN, ..good }),
        ("i_d_ref", CurrentSample { i_dq_ref: Dq::new(f64::NAN, IQ), ..good }),
        ("i_q_ref", CurrentSample { i_dq_ref: Dq::new(0.0, f64::INFINITY), ..good }),
    ];
    for (field, bad) in bad_samples {
        let e: InputError = c.sample(&bad).unwrap_err();
        assert_eq!(e.field, field);
        assert_eq!(e.kind(), ErrorKind::InvalidInput);
        assert_eq!(c, before, "{field}");
    }
    let bad_ticks = [
        ("i_a", Abc::new(f64::NAN, 0.0, 0.0), DT),
        ("i_b", Abc::new(0.0, f64::INFINITY, 0.0), DT),
        ("i_c", Abc::new(0.0, 0.0, f64::NAN), DT),
        ("hold", Abc::new(0.0, 0.0, 0.0), -DT),
        ("hold", Abc::new(0.0, 0.0, 0.0), f64::NAN),
    ];
    for (field, i, hold) in bad_ticks {
        let e = c.tick(i, hold).unwrap_err();
        assert_eq!(e.field, field);
        assert!(e.to_string().contains(field));
        assert_eq!(c, before, "{field}");
    }
    // Through the controller: the speed loop is not touched either.
    let mut foc = FocController::with_current_controller(FocConfig::chbeb2009(), hysteresis()).unwrap();
    let input = FocInput {
        i_ab: good.i_ab,
        theta: 0.4,
        omega: 300.0,
        speed_ref: 400.0,
        dc_voltage: VDC,
        v_injection: Default::default(),
    };
    foc.step(input).unwrap();
    let before = foc;
    assert_eq!(foc.step(FocInput { dc_voltage: -1.0, ..input }).unwrap_err().field, "dc_voltage");
    assert_eq!(foc.tick(Abc::new(0.0, f64::NAN, 0.0), DT).unwrap_err().field, "i_b");
    assert_eq!(foc, before);
    // Huge but finite values are not errors, and do not panic.
    let huge = CurrentSample { i_dq_ref: Dq::new(1e300, -1e300), theta: 1e30, omega: 1e30, ..good };
    assert!(c.sample(&huge).is_ok());
    assert!(c.tick(Abc::new(1e300, 0.0, -1e300), 1e300).is_ok());
}

/// The reference is held to the current limit, its direction kept; reset returns to construction.
#[test]
fn reference_is_limited_and_reset_forgets() {
    let mut c = hysteresis();
    let fresh = c;
    let s = CurrentSample { i_dq_ref: Dq::new(-30.0, 40.0), dc_voltage: VDC, ..Default::default() };
    let cmd = c.sample(&s).unwrap();
    assert!(cmd.voltage_limited, "50 A asked from 0 A: the comparators are saturated");
    // θ = 0: the limited reference (−9, 12) A has i*_a = −9 A; with zero current leg a goes low and
    // the b and c legs follow the signs of their references.
    let state = c.tick(Abc::new(0.0, 0.0, 0.0), DT).unwrap().unwrap();
    let want = Rotation::new(0.0).inverse_park(Dq::new(-9.0, 12.0)).to_abc();
    assert_eq!(state, SwitchState::new(want.a > 0.0, want.b > 0.0, want.c > 0.0));
    assert!(c.transitions() > 0);
    c.reset();
    assert_eq!(c, fresh);
    assert_eq!(c.tick(Abc::new(0.0, 0.0, 0.0), DT), Ok(None));
}
