//! The faer backend follows the fixed-size filter step for step (same model through the `Fixed`
//! adapter), and refuses mismatched dimensions without changing anything.
#![cfg(feature = "faer")]

mod common;

use common::pmsm::{Currents, Pmsm, Trace};
use ekf::dynamic::faer::{Col, Mat};
use ekf::dynamic::{DynEkf, Fixed};
use ekf::{CovarianceForm, Ekf, Error};

fn to_mat<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Mat<f64> {
    Mat::from_fn(R, C, |i, j| m[(i, j)])
}

#[test]
fn faer_backend_matches_fixed_size_filter() {
    let (q, r, p0) = common::pmsm::noise::<f64>();
    let x0 = nalgebra::Vector4::new(0.0, 0.0, 0.0, 0.3);
    let model = Pmsm::<f64>::chbeb2009();
    for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
        let mut fixed = Ekf::new(x0, p0, q, r).expect("valid").with_form(form);
        let mut dynamic = DynEkf::new(Col::from_fn(4, |i| x0[i]), to_mat(&p0), to_mat(&q), to_mat(&r))
            .expect("valid")
            .with_form(form);
        let mut trace = Trace::new(9);
        for _ in 0..2000 {
            let s = trace.next_sample();
            let inn = fixed.step(&model, &s.u, 5e-4, &Currents, &s.z).expect("fixed step");
            dynamic
                .predict(&Fixed::<_, 4, 2>::new(&model), Col::from_fn(2, |i| s.u[i]).as_ref(), 5e-4)
                .expect("predict");
            let nis = dynamic
                .update(&Fixed::<_, 4, 2>::new(&Currents), Col::from_fn(2, |i| s.z[i]).as_ref())
                .expect("update");
            assert!((nis - inn.nis).abs() <= 1e-9 * (1.0 + inn.nis), "{form:?}: NIS {nis} vs {}", inn.nis);
        }
        let scale = fixed.covariance().amax();
        for i in 0..4 {
            assert!((dynamic.state()[i] - fixed.state()[i]).abs() < 1e-9 * (1.0 + fixed.state()[i].abs()));
            for j in 0..4 {
                assert!((dynamic.covariance()[(i, j)] - fixed.covariance()[(i, j)]).abs() < 1e-9 * scale);
            }
        }
    }
}

#[test]
fn dimension_mismatch_and_bad_data_change_nothing() {
    let (q, r, p0) = common::pmsm::noise::<f64>();
    let mut f = DynEkf::new(Col::zeros(4), to_mat(&p0), to_mat(&q), to_mat(&r)).expect("valid");
    let before = (f.state().to_owned(), f.covariance().to_owned());
    let model = Pmsm::<f64>::chbeb2009();
    let e = f.predict(&Fixed::<_, 4, 2>::new(&model), Col::<f64>::zeros(3).as_ref(), 5e-4).unwrap_err();
    assert!(matches!(e, Error::DimensionMismatch { expected: 2, found: 3, .. }), "{e}");
    let e = f
        .update(&Fixed::<_, 4, 2>::new(&Currents), Col::from_fn(2, |i| [0.0, f64::NAN][i]).as_ref())
        .unwrap_err();
    assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
    assert_eq!(before, (f.state().to_owned(), f.covariance().to_owned()));
    assert!(DynEkf::new(Col::zeros(4), to_mat(&p0), to_mat(&q), Mat::<f64>::zeros(2, 2)).is_err());
}
