//! f32 soak: the classic sensorless-PMSM filter run for a long noisy trace must keep `P` symmetric and
//! positive definite after every step, for each covariance form. 10⁷ steps per form take about 10 s
//! (one thread per form), so the full soak is part of the suite.

mod common;

use common::pmsm::{Currents, Pmsm, Trace};
use common::{cast, is_spd};
use ekf::{CovarianceForm, Ekf};

struct Outcome {
    failures: usize,
    first_failure: Option<usize>,
    max_angle_error: f64,
}

fn soak(form: CovarianceForm, steps: usize, seed: u64) -> Outcome {
    let (q, r, p0) = common::pmsm::noise::<f64>();
    let mut trace = Trace::new(seed);
    let mut f =
        Ekf::<f32, 4, 2>::new(nalgebra::Vector4::new(0.0, 0.0, 0.0, 0.3), cast(&p0), cast(&q), cast(&r))
            .expect("the soak noise matrices are valid")
            .with_form(form)
            // The production path, on the model's declared structure (the checked path computes the
            // same values; the property tests hold the two together).
            .with_pattern_check(false);
    let (model, sensor) = (Pmsm::<f32>::chbeb2009(), Currents);
    let mut out = Outcome { failures: 0, first_failure: None, max_angle_error: 0.0 };
    for k in 0..steps {
        let s = trace.next_sample();
        let ok = f.step(&model, &cast(&s.u), 5e-4, &sensor, &cast(&s.z)).is_ok() && is_spd(f.covariance());
        if !ok {
            out.failures += 1;
            out.first_failure.get_or_insert(k);
        }
        // Ignore the first second (convergence) and the slow parts of the sweep, where the angle is
        // unobservable from the back-EMF.
        if k > 2000 && s.truth[2].abs() > 500.0 {
            let e = (f.state()[3] as f64 - s.truth[3] + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            out.max_angle_error = out.max_angle_error.max(e.abs());
        }
    }
    out
}

fn run_all(steps: usize) {
    let forms = [CovarianceForm::Joseph, CovarianceForm::Symmetrised];
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = forms.iter().map(|&form| s.spawn(move || soak(form, steps, 7))).collect();
        handles.into_iter().map(|h| h.join().expect("soak thread panicked")).collect()
    });
    for (form, r) in forms.iter().zip(&results) {
        println!(
            "{form:?}: {steps} steps, {} failures (first at {:?}), max |angle error| above 500 rad/s {:.3} rad",
            r.failures, r.first_failure, r.max_angle_error
        );
    }
    for (form, r) in forms.iter().zip(&results) {
        assert_eq!(
            r.failures, 0,
            "{form:?}: P lost symmetry or definiteness (first at step {:?})",
            r.first_failure
        );
        // The filter must also still be tracking at the end, not just numerically alive.
        assert!(r.max_angle_error < 0.5, "{form:?}: angle error {} rad", r.max_angle_error);
    }
}

#[test]
fn f32_soak_1e7_steps_keeps_p_symmetric_positive_definite() {
    run_all(10_000_000);
}
