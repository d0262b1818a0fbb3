//! The state machine and the step's fault handling, driven with hand-made board samples and with the
//! simulated machine behind the pulse test.

use pmsm_model::frames::{Abc, AlphaBeta, angle_diff};
use pmsm_model::magnetics::{Linear, SaturatingD};
use pmsm_model::params::{MotorParams, MotorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Probe, ProbeErrorKind};
use sensorless_drive::{
    Command, DefaultEstimator, Drive, DriveError, DriveSettings, Estimator, Event, FaultReason, Output,
    PhaseKind, PulseResponse, Sample,
};

const TS: f64 = 500e-6;

/// The drive without the motion check: it starts with the pulse test and waits for standstill after a
/// fault (the catch has tests of its own below).
fn drive() -> Drive<f64> {
    Drive::new(DriveSettings { catch: None, ..DriveSettings::chbeb2009() }).unwrap()
}

/// The estimator's state and covariance, whichever filter it is.
fn filter_state(d: &Drive<f64>) -> Vec<f64> {
    match d.estimator() {
        DefaultEstimator::FourState(e) => {
            e.filter().state().iter().chain(e.filter().covariance().iter()).copied().collect()
        }
        DefaultEstimator::Adaptive(e) => {
            e.filter().state().iter().chain(e.filter().covariance().iter()).copied().collect()
        }
    }
}

/// The inductances `(Ld, Lq)` in the estimator's model.
fn estimator_inductances(d: &Drive<f64>) -> (f64, f64) {
    let (_, ld, lq, _) = match d.estimator() {
        DefaultEstimator::FourState(e) => e.model().parameters(),
        DefaultEstimator::Adaptive(e) => e.model().nameplate().parameters(),
    };
    (ld, lq)
}

fn sample(currents: Abc<f64>) -> Sample<f64> {
    Sample { currents, dc_voltage: 316.0, dt: TS, ..Sample::default() }
}

/// Steps `d` through its pulse test on `probe`, answering each pulse as a board would; returns the output
/// of the step that ended the test.
fn pulse_test<P: Probe<f64>>(d: &mut Drive<f64>, probe: &mut P) -> Output<f64> {
    let mut s = sample(Abc::new(0.0, 0.0, 0.0));
    loop {
        let out = d.step(&s);
        let Command::Pulse(p) = out.command else { return out };
        assert_eq!(out.phase, PhaseKind::Detect);
        let peak = probe.pulse(p.vector, p.duration).map(|i| Abc::new(i.a, i.b, i.c));
        let response = match (peak, probe.decay(p.decay_timeout)) {
            (Ok(peak), Ok(decay_time)) => PulseResponse::Applied { peak, decay_time },
            _ => PulseResponse::Failed(ProbeErrorKind::Other),
        };
        s = Sample { pulse: Some(response), ..s };
    }
}

#[test]
fn detect_seed_run_on_the_saturating_motor() {
    let mut d = drive();
    let p = MotorParams::chbeb2009();
    let theta = 4.0; // beyond 180°: the polarity test must flip the modulo-180° angle
    let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Free);
    sim.set_angle(theta);
    let mut probe = SimProbe::new(sim, 316.0);
    let out = pulse_test(&mut d, &mut probe);
    assert_eq!(out.command, Command::Resync);
    assert_eq!(out.phase, PhaseKind::Seed);
    let Some(Event::Detected(det)) = out.event else { panic!("{:?}", out.event) };
    let angle = det.angle().unwrap();
    assert!(angle_diff(angle, theta).abs() < 5f64.to_radians(), "angle {angle}");
    assert_eq!(d.detection(), Some(&det));
    // The next step seeds and already runs the loop.
    d.set_speed_reference(100.0);
    let out = d.step(&sample(Abc::new(0.0, 0.0, 0.0)));
    assert_eq!(out.phase, PhaseKind::Run);
    let Some(Event::Seeded(seed)) = out.event else { panic!("{:?}", out.event) };
    assert_eq!(seed.angle, angle);
    // The seed's uncertainty: the detection's noise floor is zero here (sensor_noise = 20 mA, but the
    // probe is exact), so at least the configured floor.
    assert!(seed.sigma >= d.settings().ekf.min_seed_sigma);
    assert!((d.estimator().estimate().theta - angle).abs() < 1e-9);
    assert!(matches!(out.command, Command::Duties(_)));
}

#[test]
fn ambiguous_polarity_faults_and_the_policy_restarts_at_standstill() {
    // Without saturation the long pulses cannot tell north from south.
    let mut d = drive();
    let p = MotorParams::chbeb2009();
    let mut probe = SimProbe::new(Simulator::new(p, Linear::new(&p), RotorMode::Locked), 316.0);
    let out = pulse_test(&mut d, &mut probe);
    assert_eq!(out.command, Command::Resync);
    assert!(matches!(out.event, Some(Event::Detected(d)) if d.angle().is_none()), "{out:?}");
    assert!(matches!(out.fault, Some(FaultReason::AmbiguousPolarity { .. })), "{out:?}");
    assert!(matches!(d.seed(0.0, 0.1), Err(DriveError::Phase { phase: PhaseKind::Fault, .. })));
    // At standstill (no current), the policy restarts after 20 ms = 40 samples at zero voltage.
    let zero = sample(Abc::new(0.0, 0.0, 0.0));
    let mut restarted_after = None;
    for k in 1..=1000 {
        let out = d.step(&zero);
        assert_eq!(out.command, Command::zero_voltage());
        if out.event == Some(Event::Restarted) {
            restarted_after = Some(k);
            break;
        }
    }
    assert_eq!(restarted_after, Some(40));
    // The next step begins the new test.
    assert!(matches!(d.step(&zero).command, Command::Pulse(_)));
    assert_eq!(d.phase(), PhaseKind::Detect);
    assert_eq!(d.restarts(), 1);
}

#[test]
fn a_turning_rotor_postpones_the_restart() {
    let mut d = drive();
    d.trip(FaultReason::HardwareTrip);
    // 0.3 A of short-circuit current: the rotor still turns.
    for _ in 0..1000 {
        assert_ne!(d.step(&sample(Abc::new(0.3, -0.15, -0.15))).event, Some(Event::Restarted));
    }
    assert_eq!(d.phase(), PhaseKind::Fault);
}

#[test]
fn the_pulse_request_stands_until_answered_and_a_probe_failure_is_a_fault() {
    let mut d = drive();
    let first = d.step(&sample(Abc::new(0.0, 0.0, 0.0)));
    let again = d.step(&sample(Abc::new(0.0, 0.0, 0.0)));
    assert_eq!(first.command, again.command);
    let Command::Pulse(p) = first.command else { panic!() };
    assert!(d.seed(0.0, 0.1).is_err(), "no seed once the test has begun");
    let failed =
        Sample { pulse: Some(PulseResponse::Failed(ProbeErrorKind::DecayTimeout)), ..sample(Abc::default()) };
    let out = d.step(&failed);
    let Some(FaultReason::Detection(pulse_position::Error::Probe { vector, error })) = out.fault else {
        panic!("{out:?}")
    };
    assert_eq!((vector, error), (p.vector, ProbeErrorKind::DecayTimeout));
}

#[test]
fn outside_run_the_step_holds_zero_voltage_and_the_fault_input_disables() {
    let mut d = drive();
    d.trip(FaultReason::HardwareTrip);
    assert_eq!(d.step(&sample(Abc::new(1.0, -0.5, -0.5))).command, Command::zero_voltage());
    let out = d.step(&Sample { fault_input: true, ..sample(Abc::default()) });
    assert_eq!(out.command, Command::Disable);
    assert_eq!(d.fault(), Some(&FaultReason::HardwareTrip));
}

#[test]
fn overcurrent_trips_with_the_value() {
    let mut d = drive();
    d.seed(0.0, 0.01).unwrap();
    d.set_speed_reference(100.0);
    d.step(&sample(Abc::new(0.0, 0.0, 0.0)));
    let out = d.step(&sample(Abc::new(19.0, -9.5, -9.5)));
    assert_eq!(out.command, Command::zero_voltage());
    assert_eq!(d.fault(), Some(&FaultReason::Overcurrent { current: 19.0, limit: 18.0 }));
    assert_eq!(out.fault, Some(FaultReason::Overcurrent { current: 19.0, limit: 18.0 }));
    // Reported once, at the step that stopped the drive.
    assert_eq!(d.step(&sample(Abc::new(0.0, 0.0, 0.0))).fault, None);
    assert!(matches!(d.seed(0.0, 0.1), Err(DriveError::Phase { operation: "seed", .. })));
}

#[test]
fn bad_samples_are_faults_not_panics_and_leave_the_estimate_alone() {
    for (bad, input) in [
        (Sample { currents: Abc::new(f64::NAN, 0.0, 0.0), ..sample(Abc::default()) }, "currents"),
        (Sample { dc_voltage: 0.0, ..sample(Abc::default()) }, "dc_voltage"),
        (Sample { dc_voltage: f64::INFINITY, ..sample(Abc::default()) }, "dc_voltage"),
        (Sample { dt: -1e-3, ..sample(Abc::default()) }, "dt"),
        (Sample { dt: f64::NAN, ..sample(Abc::default()) }, "dt"),
    ] {
        let mut d = drive();
        d.seed(0.0, 0.01).unwrap();
        let before = filter_state(&d);
        d.step(&bad);
        match d.fault() {
            Some(FaultReason::InvalidSample { input: i, .. }) => assert_eq!(*i, input),
            other => panic!("{input}: {other:?}"),
        }
        assert_eq!(filter_state(&d), before);
    }
}

/// Currents that no motor at standstill with zero voltage history could produce: a rotating 10 A vector
/// at 50 Hz seen by a filter seeded at rest, until the drive faults (`gate`: the EKF's innovation gate).
/// The estimate it drags along would also trip the overload check, which is set out of the way.
fn drive_implausible_currents(gate: f64, edit: fn(&mut DriveSettings<f64>)) -> (u32, FaultReason<f64>) {
    let mut settings = DriveSettings::chbeb2009();
    settings.monitor.overload_speed = 1e9;
    settings.ekf.max_nis = gate;
    edit(&mut settings);
    let mut d = Drive::new(settings).unwrap();
    d.seed(0.0, 0.01).unwrap();
    for k in 0..200_u32 {
        let a = f64::from(k) * 0.157;
        let i = AlphaBeta::new(10.0 * a.cos(), 10.0 * a.sin()).to_abc();
        d.step(&sample(i));
        if let Some(reason) = d.fault() {
            return (k, *reason);
        }
    }
    panic!("no fault in 200 samples");
}

#[test]
fn innovations_far_beyond_the_model_trip_the_divergence_monitor() {
    // With the gate open, the mean NIS over the window is what stops the drive.
    let (k, reason) = drive_implausible_currents(1e300, |_| ());
    assert!(matches!(reason, FaultReason::Divergence { mean_nis, limit } if mean_nis > limit), "{reason:?}");
    // The window must be full before it can trip.
    assert!(k as usize + 1 >= sensorless_drive::NIS_WINDOW, "tripped after {k} samples");
    // With the default gate (NIS 1e5) the default estimator's mean NIS trips first too (about 6300
    // after 57 samples), before any sample is refused.
    let gate = DriveSettings::<f64>::chbeb2009().ekf.max_nis;
    let (k, reason) = drive_implausible_currents(gate, |_| ());
    assert!(matches!(reason, FaultReason::Divergence { .. }), "after {k}: {reason:?}");
    // In the textbook form the samples grow out of the gate as the currents run away from the
    // prediction, and the sixth refused in a row stops the drive with its own reason.
    let (k, reason) = drive_implausible_currents(gate, |s| s.adaptive = s.adaptive.map(|a| a.at_estimate()));
    assert_eq!(reason, FaultReason::Estimator(sensorless_drive::EstimatorErrorKind::Rejected), "after {k}");
}

#[test]
fn invalid_settings_name_their_field() {
    let check = |edit: fn(&mut DriveSettings<f64>), field: &str| {
        let mut s = DriveSettings::chbeb2009();
        edit(&mut s);
        let Err(DriveError::Config(e)) = Drive::new(s) else { panic!("{field} accepted") };
        assert_eq!(e.field, field);
    };
    check(|s| s.ekf.r_current = 0.0, "ekf.r_current");
    check(|s| s.monitor.nis_limit = f64::INFINITY, "monitor.nis_limit");
    check(|s| s.foc.max_current = -1.0, "foc.max_current");
    check(|s| s.detector.long_pulse = 0.0, "detector.long_pulse");
    check(|s| s.restart.delay = f64::NAN, "restart.delay");
    check(
        |s| {
            s.commission = Some(sensorless_drive::CommissionSettings {
                current: 16.0,
                ..sensorless_drive::CommissionSettings::chbeb2009()
            })
        },
        "commission.current",
    );
    check(
        |s| s.ekf.discretisation = sensorless_drive::Discretisation::Rk4 { substeps: 0 },
        "ekf.discretisation.substeps",
    );
    // A wave beyond half the voltage circle (91.2 V of 182.4 V on the 316 V link).
    check(
        |s| s.injection = s.injection.map(|i| sensorless_drive::InjectionSettings { voltage: 100.0, ..i }),
        "injection.voltage",
    );
}

#[test]
fn the_injection_is_sized_to_the_link() {
    // The built-in wave takes a third of the circle, and half is the most it may take.
    let mut s = DriveSettings::<f64>::chbeb2009();
    s.injection = Some(sensorless_drive::InjectionSettings::for_link(316.0));
    assert!(s.validate().is_ok());
    let half = 316.0 / (2.0 * 3f64.sqrt());
    s.injection = s.injection.map(|i| sensorless_drive::InjectionSettings { voltage: half, ..i });
    assert!(s.validate().is_ok());
    s.injection = s.injection.map(|i| sensorless_drive::InjectionSettings { voltage: 1.01 * half, ..i });
    let e = s.validate().unwrap_err();
    assert_eq!((e.field.to_string(), e.value), ("injection.voltage".to_string(), 1.01 * half));
}

#[test]
fn f32_drive_runs_the_same_step() {
    let mut d =
        Drive::new(DriveSettings::<f32> { catch: None, injection: None, ..DriveSettings::chbeb2009() })
            .unwrap();
    d.seed(0.3, 0.05).unwrap();
    d.set_speed_reference(100.0);
    let out = d.step(&Sample {
        currents: Abc::new(0.1, -0.05, -0.05),
        dc_voltage: 316.0,
        dt: 500e-6,
        ..Sample::default()
    });
    assert_eq!(out.phase, PhaseKind::Run);
    let Command::Duties(duties) = out.command else { panic!() };
    // Accelerating from rest: the q voltage leads the angle, so the duties differ from 50 %.
    assert!(duties.to_array().iter().any(|x| (x - 0.5).abs() > 1e-3), "{duties:?}");
    assert!(out.telemetry.estimate.nis.is_some());
}

#[test]
fn the_estimator_seam_takes_any_estimator() {
    // The drive runs on the trait alone: a shared estimator behind `&mut`.
    let settings = DriveSettings::<f64>::chbeb2009();
    let mut ekf = sensorless_drive::EkfEstimator::pmsm(&settings.motor, settings.ekf).unwrap();
    let foc = foc_controller::FocController::new(settings.foc).unwrap();
    {
        let mut d = Drive::with_parts(settings, &mut ekf, foc).unwrap();
        d.seed(1.0, 0.05).unwrap();
        d.step(&sample(Abc::new(0.0, 0.0, 0.0)));
    }
    assert!((ekf.estimate().theta - 1.0).abs() < 1e-6);
}

/// Steps `d` at `dt` on `probe`'s machine, answering shorts and pulses and holding the gates off on
/// `Disable`, until `stop` says so or `n` calls; the outputs.
fn run_catch<M: pmsm_model::magnetics::MagneticModel<f64>>(
    d: &mut Drive<f64>,
    probe: &mut SimProbe<f64, M>,
    n: usize,
    stop: impl Fn(&Output<f64>) -> bool,
) -> Vec<Output<f64>> {
    let mut outs = Vec::new();
    let mut s = sample(Abc::default());
    for _ in 0..n {
        s.currents = probe.simulator().currents();
        let out = d.step(&s);
        outs.push(out);
        if stop(&out) {
            break;
        }
        s.pulse = None;
        s.dt = TS;
        let answer =
            |i: Result<pulse_position::PhaseCurrents<f64>, _>, probe: &mut SimProbe<f64, M>, timeout| {
                let peak = i.map(|i| Abc::new(i.a, i.b, i.c));
                match (peak, probe.decay(timeout)) {
                    (Ok(peak), Ok(decay_time)) => PulseResponse::Applied { peak, decay_time },
                    _ => PulseResponse::Failed(ProbeErrorKind::Other),
                }
            };
        match out.command {
            Command::Short { duration, decay_timeout } => {
                let r = answer(probe.short(duration), probe, decay_timeout);
                let PulseResponse::Applied { decay_time, .. } = r else { panic!("{r:?}") };
                s.dt = duration + decay_time;
                s.pulse = Some(r);
            }
            Command::Pulse(p) => {
                let r = answer(probe.pulse(p.vector, p.duration), probe, p.decay_timeout);
                let PulseResponse::Applied { decay_time, .. } = r else { panic!("{r:?}") };
                s.dt = p.duration + decay_time;
                s.pulse = Some(r);
            }
            Command::Disable | Command::Resync => probe.hold_off(TS),
            Command::Duties(duties) => {
                let inv = pmsm_model::params::InverterParams::chbeb2009();
                probe.simulator_mut().step_pwm(duties, &inv, pmsm_model::inverter::PwmMode::Averaged, TS);
            }
            Command::Switching => unreachable!(),
        }
    }
    outs
}

#[test]
fn with_the_catch_a_stopped_rotor_passes_into_the_pulse_test() {
    let mut d = Drive::new(DriveSettings::chbeb2009()).unwrap();
    assert_eq!(d.phase(), PhaseKind::Catch);
    let p = MotorParams::chbeb2009();
    let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Locked);
    sim.set_angle(2.0);
    let mut probe = SimProbe::new(sim, 316.0);
    let outs = run_catch(&mut d, &mut probe, 200, |o| matches!(o.command, Command::Pulse(_)));
    let verdict = outs.iter().find_map(|o| match o.event {
        Some(Event::Motion(m)) => Some(m),
        _ => None,
    });
    assert_eq!(verdict, Some(pulse_position::motion::Motion::AtRest));
    assert_eq!(d.phase(), PhaseKind::Detect);
}

#[test]
fn with_the_catch_a_turning_rotor_is_seeded_with_its_angle_and_speed() {
    let mut d = Drive::new(DriveSettings::chbeb2009()).unwrap();
    let p = MotorParams::chbeb2009();
    let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::FixedSpeed);
    sim.set_angle(1.0);
    sim.set_speed(-600.0); // about -1150 rpm
    let mut probe = SimProbe::new(sim, 316.0);
    let outs = run_catch(&mut d, &mut probe, 200, |o| matches!(o.event, Some(Event::Seeded(_))));
    let Some(Event::Seeded(seed)) = outs.last().unwrap().event else { panic!("{:?}", outs.last()) };
    assert!(!outs.iter().any(|o| matches!(o.command, Command::Pulse(_))), "no pulse test on a turning rotor");
    let e = angle_diff(seed.angle, probe.simulator().angle()).to_degrees();
    assert!(e.abs() < 15.0, "seed {e}° off");
    assert!((seed.omega + 600.0).abs() < 30.0, "{}", seed.omega);
    assert!(seed.speed_sigma.is_some());
}

#[test]
fn with_the_catch_a_fault_turns_the_gates_off_and_restarts_after_the_delay() {
    let mut d = Drive::new(DriveSettings::chbeb2009()).unwrap();
    d.trip(FaultReason::HardwareTrip);
    // Whatever the currents do: 20 ms = 40 samples with the gates off.
    let mut restarted_after = None;
    for k in 1..=100 {
        let out = d.step(&sample(Abc::new(0.4, -0.2, -0.2)));
        assert_eq!(out.command, Command::Disable);
        if out.event == Some(Event::Restarted) {
            restarted_after = Some(k);
            break;
        }
    }
    assert_eq!(restarted_after, Some(40));
    assert!(matches!(d.step(&sample(Abc::default())).command, Command::Short { .. }));
}

/// The drive without the catch, told the built-in motor with `Ld ×ld` and `Lq ×lq`.
fn told(ld: f64, lq: f64) -> DriveSettings<f64> {
    let p = MotorParams::<f64>::chbeb2009();
    let motor = MotorParams::new(MotorSpec { ld: ld * p.ld(), lq: lq * p.lq(), ..p.spec() }).unwrap();
    DriveSettings { motor, catch: None, ..DriveSettings::chbeb2009() }
}

/// The pulse test of `settings` on the saturating built-in motor at rest at 1 rad; the drive after it.
fn detected(settings: DriveSettings<f64>) -> Drive<f64> {
    let mut d = Drive::new(settings).unwrap();
    let mut sim = Simulator::new(MotorParams::chbeb2009(), SaturatingD::chbeb2009(), RotorMode::Locked);
    sim.set_angle(1.0);
    let out = pulse_test(&mut d, &mut SimProbe::new(sim, 316.0));
    assert_eq!(out.phase, PhaseKind::Seed, "{out:?}");
    d
}

#[test]
fn the_pulse_test_gives_the_estimator_the_inductances_it_measured() {
    let truth = MotorParams::<f64>::chbeb2009();
    let d = detected(told(0.9, 1.1));
    let believed = d.settings().motor;
    // A noiseless probe: what is left is the fit's (the d axis saturates, 0.4 %) and the blend's
    // (told 10 % off at 5 % against the exact probe's floor, next to nothing).
    assert!((believed.ld() / truth.ld() - 1.0).abs() < 5e-3, "Ld {}", believed.ld());
    assert!((believed.lq() / truth.lq() - 1.0).abs() < 5e-3, "Lq {}", believed.lq());
    assert_eq!(estimator_inductances(&d), (believed.ld(), believed.lq()));
    // The 4-state EKF is given them too.
    let four = detected(DriveSettings { adaptive: None, ..told(0.9, 1.1) });
    assert_eq!(estimator_inductances(&four), (four.settings().motor.ld(), four.settings().motor.lq()));
    // The rest of the motor stays as told.
    assert_eq!(believed.rs(), truth.rs());
    assert_eq!(believed.psi_f(), truth.psi_f());
}

#[test]
fn inductances_far_from_the_told_ones_or_not_wanted_are_not_used() {
    // Told 40 % high: the measurement is 29 % below it, inside the default ±30 %, and is believed.
    let near = detected(told(1.0, 1.4));
    assert!((near.settings().motor.lq() / MotorParams::<f64>::chbeb2009().lq() - 1.0).abs() < 5e-3);
    // Told 50 % high: 33 % below, outside; the told values stay, in the settings and the estimator.
    let settings = told(1.0, 1.5);
    let far = detected(settings);
    assert_eq!(far.settings().motor, settings.motor);
    assert_eq!(estimator_inductances(&far).1, settings.motor.lq());
    // Not wanted.
    let settings = DriveSettings { inductances: None, ..told(0.9, 1.1) };
    assert_eq!(detected(settings).settings().motor, settings.motor);
}
