//! PI controller: open-loop step against the closed form, closed loop on an exactly discretised R-L
//! axis against the first-order closed form the tuning rule promises, and anti-windup.

use foc_controller::tuning::current_pi;
use foc_controller::{Pi, PiGains};

const TS: f64 = 500e-6;
const R: f64 = 1.4;
const LQ: f64 = 7.58e-3;

/// An R-L axis with the voltage held over each sample: `i_{k+1} = a i_k + b v_k` (exact).
struct Axis {
    a: f64,
    b: f64,
    i: f64,
}

impl Axis {
    fn new() -> Self {
        let a = (-R * TS / LQ).exp();
        Self { a, b: (1.0 - a) / R, i: 0.0 }
    }
    fn step(&mut self, v: f64) {
        self.i = self.a * self.i + self.b * v;
    }
}

#[test]
fn open_loop_step_is_kp_e_plus_ki_e_t() {
    let g = PiGains { kp: 3.0, ki: 250.0 };
    let mut pi = Pi::new(g, TS, -1e9, 1e9).unwrap();
    let e = 0.8;
    for k in 0..1000 {
        // u(t) = Kp e + Ki e t at t = k Ts (forward-Euler integrator: the output at t includes ∫ up to t).
        let t = k as f64 * TS;
        let closed = g.kp * e + g.ki * e * t;
        let u = pi.step(e);
        assert!((u - closed).abs() <= 1e-12 * closed.abs().max(1.0), "k = {k}: {u} vs {closed}");
    }
}

#[test]
fn tuned_current_loop_is_first_order_at_the_samples() {
    let wc = 1000.0;
    let mut pi = Pi::new(current_pi(R, LQ, TS, wc).unwrap(), TS, -1e6, 1e6).unwrap();
    let mut axis = Axis::new();
    let i_ref = 7.16;
    let p = (-wc * TS).exp();
    for k in 0..40 {
        let closed = i_ref * (1.0 - p.powi(k));
        assert!((axis.i - closed).abs() < 1e-12, "k = {k}: {} vs {closed}", axis.i);
        let v = pi.step(i_ref - axis.i);
        axis.step(v);
    }
}

/// Runs a step of 10 A on the axis with the voltage limited to ±20 V (steady state needs 14 V, the
/// first sample asks for 62 V) and returns the peak current.
fn peak_after_saturation(mut controller: impl FnMut(f64) -> f64) -> (f64, f64) {
    let mut axis = Axis::new();
    let mut peak: f64 = 0.0;
    for _ in 0..400 {
        let v = controller(10.0 - axis.i);
        axis.step(v);
        peak = peak.max(axis.i);
    }
    (peak, axis.i)
}

#[test]
fn anti_windup_recovers_without_the_overshoot_of_a_plain_integrator() {
    let g = current_pi(R, LQ, TS, 1000.0).unwrap();
    let (lo, hi) = (-20.0, 20.0);

    let mut pi = Pi::new(g, TS, lo, hi).unwrap();
    let (protected_peak, protected_end) = peak_after_saturation(|e| pi.step(e));

    // The unprotected textbook form: the integrator keeps integrating while the output is clamped.
    let mut x = 0.0_f64;
    let (plain_peak, plain_end) = peak_after_saturation(|e| {
        let u = (g.kp * e + x).clamp(lo, hi);
        x += g.ki * TS * e;
        u
    });

    println!("peak: protected {protected_peak:.3} A, plain {plain_peak:.3} A (reference 10 A)");
    // Both reach the reference eventually (integral action) ...
    assert!((protected_end - 10.0).abs() < 1e-6 && (plain_end - 10.0).abs() < 1e-3);
    // ... but only the protected one without overshoot: it leaves the limit as the error shrinks.
    assert!(protected_peak < 10.0 * 1.005, "protected peak {protected_peak}");
    assert!(plain_peak > 10.0 * 1.15, "plain peak {plain_peak}");
}

#[test]
fn external_limit_is_tracked() {
    // The current controller limits the PI output elsewhere and reports what it applied.
    let mut pi = Pi::new(PiGains { kp: 2.0_f64, ki: 100.0 }, 1e-3, -1e3, 1e3).unwrap();
    for _ in 0..50 {
        let e = 5.0;
        let _wanted = pi.unlimited(e);
        pi.track(e, 3.0);
    }
    // The next output is the applied 3 V plus one integration step, not 50 steps of wind-up.
    assert!((pi.unlimited(5.0) - (3.0 + 100.0 * 1e-3 * 5.0)).abs() < 1e-12);
}

#[test]
fn invalid_configuration_names_the_field() {
    let g = PiGains { kp: 1.0, ki: 1.0 };
    assert_eq!(Pi::new(PiGains { kp: -1.0, ki: 1.0 }, TS, -1.0, 1.0).unwrap_err().field, "kp");
    assert_eq!(Pi::new(PiGains { kp: 1.0, ki: f64::NAN }, TS, -1.0, 1.0).unwrap_err().field, "ki");
    assert_eq!(Pi::new(g, 0.0, -1.0, 1.0).unwrap_err().field, "ts");
    let e = Pi::new(g, TS, 1.0, 1.0).unwrap_err();
    assert_eq!(e.field, "max");
    assert_eq!(e.value, 1.0);
}
