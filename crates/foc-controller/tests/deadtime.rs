//! Dead-time compensation against the plant's dead-time model (`pmsm_model::inverter`): the averaged
//! closed form, continuity through zero current, validation, and the switching plant in closed loop.

use foc_controller::{
    CurrentInput, DeadTimeCompensation, DeadTimeCompensator, FocConfig, FocController, FocOutput,
};
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::inverter::{PwmMode, averaged_phase_voltages, pole_to_phase};
use pmsm_model::magnetics::Linear;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sim::{RotorMode, Simulator};
use proptest::prelude::*;

const VDC: f64 = 316.0;
const FC: f64 = 5e3;
const TD: f64 = 1e-6;
const BAND: f64 = 0.2;

fn settings() -> DeadTimeCompensation<f64> {
    DeadTimeCompensation { dead_time: TD, pwm_frequency: FC, current_band: BAND }
}

fn compensated_controller() -> FocController<f64> {
    FocController::new(FocConfig::chbeb2009().with_dead_time_compensation(Some(settings()))).unwrap()
}

/// Mean phase voltages the plant's averaged model produces for `duties` and phase currents `i`.
fn plant_voltages(duties: Abc<f64>, i: Abc<f64>) -> Abc<f64> {
    averaged_phase_voltages(duties, VDC, TD * FC, i)
}

proptest! {
    /// Above the band, the compensated duties make the plant produce exactly the voltages the
    /// uncompensated duties would produce without dead time, up to 98 % of the linear range (where the
    /// common-mode shift keeps every corrected duty inside [0, 1]).
    #[test]
    fn compensated_duties_reproduce_the_command_above_the_band(
        v_frac in 0.0..0.98_f64,
        v_angle in 0.0..core::f64::consts::TAU,
        i_amp in 0.5..15.0_f64,
        i_angle in 0.0..core::f64::consts::TAU,
    ) {
        let i_ab = AlphaBeta::from_angle(i_angle) * i_amp;
        let i = i_ab.to_abc();
        prop_assume!(i.to_array().iter().all(|x| x.abs() >= BAND));
        let v_cmd = AlphaBeta::from_angle(v_angle) * (v_frac * VDC / 3f64.sqrt());
        let m = foc_controller::Svpwm::new(VDC).unwrap().modulate(v_cmd);
        let ideal = pole_to_phase(m.duties * VDC);
        let c = DeadTimeCompensator::new(settings()).unwrap();
        let v = plant_voltages(c.compensate(m.duties, i_ab), i);
        for (got, want) in v.to_array().iter().zip(ideal.to_array()) {
            prop_assert!((got - want).abs() < 1e-9, "{got} V vs {want} V");
        }
        // And that is the command itself: the closed form of the modulator.
        let back = v.to_alpha_beta();
        prop_assert!((back.alpha - v_cmd.alpha).abs() < 1e-9 && (back.beta - v_cmd.beta).abs() < 1e-9);
        // Uncompensated, the same plant misses by the classic 4/3 td fc Vdc per phase for these signs.
        let raw = plant_voltages(m.duties, i);
        let expected_error = |k: usize| {
            let s = |x: f64| x.signum();
            let sgn = [s(i.a), s(i.b), s(i.c)];
            -TD * FC * VDC * (sgn[k] - (sgn[0] + sgn[1] + sgn[2]) / 3.0)
        };
        for k in 0..3 {
            prop_assert!((raw.phase(k) - ideal.phase(k) - expected_error(k)).abs() < 1e-9);
        }
    }
}

/// Through the controller at standstill (no rotation over the hold): `FocOutput::v_ab` is the voltage
/// the compensated duties produce on the dead-time plant.
#[test]
fn controller_output_voltage_is_what_the_plant_produces() {
    let mut comp = compensated_controller();
    let mut plain = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    for k in 0..24 {
        let angle = f64::from(k) * 15f64.to_radians() + 0.1;
        let input = CurrentInput {
            i_ab: AlphaBeta::from_angle(angle) * 4.0,
            theta: 0.3,
            omega: 0.0,
            i_dq_ref: Dq::new(-1.0, 6.0),
            dc_voltage: VDC,
            v_injection: Default::default(),
        };
        let (a, b): (FocOutput<f64>, FocOutput<f64>) =
            (comp.step_current(input).unwrap(), plain.step_current(input).unwrap());
        // Same command: the compensation acts on the duties only.
        assert_eq!(a.v_ab, b.v_ab);
        let v_ab = a.v_ab.unwrap();
        let produced = plant_voltages(a.duties().unwrap(), input.i_ab.to_abc()).to_alpha_beta();
        assert!((produced.alpha - v_ab.alpha).abs() < 1e-9 && (produced.beta - v_ab.beta).abs() < 1e-9);
        let uncompensated = plant_voltages(b.duties().unwrap(), input.i_ab.to_abc()).to_alpha_beta();
        // 4/3 td fc Vdc = 2.1 V in the phase with the largest current's sign pattern; at least 1.4 V.
        assert!((uncompensated - v_ab).norm() > 1.4, "{:?}", uncompensated - v_ab);
    }
}

/// The correction is continuous and Lipschitz through zero current (slope td fc / band per ampere),
/// linear inside the band and the full `td·fc` outside.
#[test]
fn correction_is_continuous_through_zero_current() {
    let c = DeadTimeCompensator::new(settings()).unwrap();
    let f = c.duty_fraction();
    assert!((f - 0.005).abs() < 1e-15 && (c.current_band() - BAND).abs() < 1e-15);
    let half = Abc::new(0.5, 0.5, 0.5);
    let corr = |ia: f64| c.compensate(half, AlphaBeta::new(ia, 0.0)).a - 0.5;
    let step = 1e-4;
    let mut prev = corr(-1.0);
    let mut ia = -1.0;
    while ia < 1.0 {
        ia += step;
        let now = corr(ia);
        // |Δd| ≤ slope × |Δi| (+ rounding): no jump anywhere, in particular not at zero.
        assert!((now - prev).abs() <= f / BAND * step * (1.0 + 1e-9) + 1e-15, "jump at {ia} A");
        prev = now;
    }
    assert_eq!(corr(0.0), 0.0);
    assert!((corr(0.5 * BAND) - 0.5 * f).abs() < 1e-15);
    assert!((corr(-0.25 * BAND) + 0.25 * f).abs() < 1e-15);
    assert!((corr(3.0) - f).abs() < 1e-15 && (corr(-3.0) + f).abs() < 1e-15);
}

/// A current that crosses zero during the hold: averaging the plant's model over the hold (the phase
/// currents linear in time, from `mid − swing` to `mid + swing`) gives the commanded voltage, while the
/// correction from the mid-hold current alone (a sign in effect, the swing being much wider than the
/// band) leaves the error of the part of the hold spent on the other side of zero.
#[test]
fn swing_over_the_hold_averages_the_sign() {
    let c = DeadTimeCompensator::new(settings()).unwrap();
    let duties = Abc::new(0.55, 0.48, 0.47);
    let ideal = pole_to_phase(duties * VDC);
    let n = 20_000;
    let mean_over_hold = |d: Abc<f64>, mid: AlphaBeta<f64>, swing: AlphaBeta<f64>| {
        let mut sum = Abc::new(0.0, 0.0, 0.0);
        for k in 0..n {
            let u = (f64::from(k) + 0.5) / f64::from(n) * 2.0 - 1.0;
            sum = sum + plant_voltages(d, (mid + swing * u).to_abc());
        }
        sum * (1.0 / f64::from(n))
    };
    // Phase a goes from −0.6 A to +1.4 A; b and c stay beyond the band on their side.
    let mid = AlphaBeta::new(0.4, -3.0);
    let swing = AlphaBeta::new(1.0, 0.0);
    let with_swing = mean_over_hold(c.compensate_over_hold(duties, mid, swing), mid, swing);
    let mid_only = mean_over_hold(c.compensate(duties, mid), mid, swing);
    let err = |v: Abc<f64>| (v.to_alpha_beta() - ideal.to_alpha_beta()).norm();
    // 1/n of the hold at a time: the discretised mean sign is exact to about 2/n of td fc Vdc.
    assert!(err(with_swing) < 1e-3, "{} V", err(with_swing));
    // Phase a is negative for 30 % of the hold: 2·0.3·td fc Vdc = 0.95 V of phase-a error, 0.63 V in αβ.
    assert!((err(mid_only) - 0.6 * TD * FC * VDC * 2.0 / 3.0).abs() < 0.02, "{} V", err(mid_only));
}

/// Near full modulation the correction is shifted in common mode rather than clipped; when the span
/// leaves no room it is clamped to [0, 1].
#[test]
fn duties_stay_in_range() {
    let c = DeadTimeCompensator::new(settings()).unwrap();
    let i = AlphaBeta::new(5.0, 0.0); // +5, −2.5, −2.5 A
    let d = c.compensate(Abc::new(0.998, 0.2, 0.1), i);
    assert!((d.a - 1.0).abs() < 1e-15 && (d.b - 0.192).abs() < 1e-12 && (d.c - 0.092).abs() < 1e-12);
    let d = c.compensate(Abc::new(1.0, 0.0, 0.0), i);
    assert!(d.to_array().iter().all(|x| (0.0..=1.0).contains(x)), "{d:?}");
}

#[test]
fn invalid_settings_are_named() {
    let field = |edit: fn(&mut DeadTimeCompensation<f64>)| {
        let mut s = settings();
        edit(&mut s);
        let cfg = FocConfig::chbeb2009().with_dead_time_compensation(Some(s));
        let e = FocController::new(cfg).unwrap_err();
        (e.field.to_string(), e.value)
    };
    assert_eq!(field(|s| s.dead_time = -1e-6), ("dead_time_compensation.dead_time".into(), -1e-6));
    assert_eq!(field(|s| s.dead_time = 100e-6), ("dead_time_compensation.dead_time".into(), 100e-6));
    assert_eq!(field(|s| s.pwm_frequency = 0.0).0, "dead_time_compensation.pwm_frequency");
    assert!(field(|s| s.current_band = f64::NAN).0 == "dead_time_compensation.current_band");
    assert_eq!(FocConfig::<f64>::chbeb2009().dead_time_compensation, None);
}

/// On the switching plant (locked rotor, 1 µs dead time), a steady d current of 5 A along phase a needs
/// `Rs · 5 A` of mean voltage. Uncompensated the PI must add the dead-time loss `4/3 td fc Vdc = 2.11 V`;
/// compensated it commands the resistive drop alone.
#[test]
fn switching_plant_needs_only_the_resistive_drop_when_compensated() {
    let p = MotorParams::chbeb2009();
    let inverter = InverterParams::new(VDC, FC, TD).unwrap();
    let steady_vd = |foc: &mut FocController<f64>| {
        let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
        let mut vd = 0.0;
        for k in 0..200 {
            let i_ab = sim.currents().to_alpha_beta();
            let input = CurrentInput {
                i_ab,
                theta: 0.0,
                omega: 0.0,
                i_dq_ref: Dq::new(5.0, 0.0),
                dc_voltage: VDC,
                v_injection: Default::default(),
            };
            let out = foc.step_current(input).unwrap();
            if k >= 150 {
                vd += out.v_dq.unwrap().d / 50.0;
            }
            sim.step_pwm(out.duties().unwrap(), &inverter, PwmMode::Switching, 500e-6);
        }
        vd
    };
    let resistive = p.rs() * 5.0;
    let loss = 4.0 / 3.0 * TD * FC * VDC;
    let plain = steady_vd(&mut FocController::new(FocConfig::chbeb2009()).unwrap());
    let comp = steady_vd(&mut compensated_controller());
    println!("vd: resistive {resistive:.4} V, uncompensated {plain:.4} V, compensated {comp:.4} V");
    assert!((plain - resistive - loss).abs() < 0.05 * loss, "{plain} V");
    assert!((comp - resistive).abs() < 0.02 * loss, "{comp} V");
}
