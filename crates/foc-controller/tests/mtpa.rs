//! MTPA against a brute-force maximisation of the torque over the current angle at fixed |i|.

use foc_controller::{CurrentReference, CurrentStrategy};

const LD: f64 = 5.47e-3;
const LQ: f64 = 7.58e-3;
const PSI: f64 = 0.061467;
const NP: f64 = 5.0;

fn torque(id: f64, iq: f64, ld: f64, lq: f64) -> f64 {
    1.5 * NP * (PSI * iq + (ld - lq) * id * iq)
}

/// The current angle maximising torque at amplitude `i`, by golden-section search on β ∈ [−π/2, π/2]
/// (the torque is unimodal there), returned as `id`.
fn brute_force_id(i: f64, ld: f64, lq: f64) -> f64 {
    let t = |b: f64| torque(-i * b.sin(), i * b.cos(), ld, lq);
    let (mut lo, mut hi) = (-core::f64::consts::FRAC_PI_2, core::f64::consts::FRAC_PI_2);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..200 {
        let (x1, x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if t(x1) < t(x2) { lo = x1 } else { hi = x2 }
    }
    -i * (0.5 * (lo + hi)).sin()
}

#[test]
fn mtpa_maximises_torque_at_fixed_amplitude() {
    for (ld, lq) in [(LD, LQ), (LQ, LD), (LD, LD * 3.0)] {
        let r = CurrentReference::new(CurrentStrategy::Mtpa, ld, lq, PSI);
        for k in 0..=60 {
            let i = 0.5 * k as f64;
            let c = r.dq(i);
            assert!((c.d.hypot(c.q) - i).abs() < 1e-12);
            let want = brute_force_id(i, ld, lq);
            assert!((c.d - want).abs() < 1e-6, "Ld {ld}, Lq {lq}, |i| = {i}: id {} vs {want}", c.d);
            // Negative amplitude: same id, reversed torque.
            let n = r.dq(-i);
            assert!(n.d == c.d && n.q == -c.q);
        }
    }
}

#[test]
fn mtpa_beats_zero_d_as_the_model_predicts() {
    let mtpa = CurrentReference::new(CurrentStrategy::Mtpa, LD, LQ, PSI);
    let zero = CurrentReference::new(CurrentStrategy::ZeroD, LD, LQ, PSI);
    // Expected from the torque equation: +2.9 % at rated 7.16 A (id = −1.59 A), +10.6 % at 15 A
    // (id = −5.58 A); the gain grows with current because the reluctance term goes as |i|².
    for (i, gain, id) in [(7.16, 1.029, -1.59), (15.0, 1.106, -5.58)] {
        let (m, z) = (mtpa.dq(i), zero.dq(i));
        let ratio = torque(m.d, m.q, LD, LQ) / torque(z.d, z.q, LD, LQ);
        assert!((ratio - gain).abs() < 1e-3 && (m.d - id).abs() < 0.01, "{i} A: ratio {ratio}, id {}", m.d);
    }
}
