//! The current-control seam: the dq PI takes the DC-link voltage per sample (and at the configured one
//! gives exactly the numbers of the fixed-link controller it replaced), any `CurrentControl` drives the
//! speed loop, and a failing one leaves the controller untouched.

use foc_controller::seams::{CurrentControlError, ErrorKind};
use foc_controller::{
    CurrentCommand, CurrentControl, CurrentController, CurrentInput, CurrentSample, FieldWeakening,
    FocConfig, FocController, FocInput, FocOutput, InputError, OperatingRegion,
};
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::inverter::pole_to_phase;

const VDC: f64 = 316.0;

/// The inputs the pinned numbers below were computed with (before the DC link became an input).
fn pinned_sample<C: CurrentControl<f64>>(foc: &mut FocController<f64, C>, k: u32) -> FocOutput<f64>
where
    C::Error: From<InputError>,
{
    let x = f64::from(k);
    let i_ab = AlphaBeta::new((x * 0.11).sin() * 9.0, (x * 0.07).cos() * 12.0);
    let (theta, omega) = (x * 0.37, (x * 0.05).sin() * 2500.0);
    if k.is_multiple_of(3) {
        let i_dq_ref = Dq::new(-3.0, x * 0.1 - 20.0);
        foc.step_current(CurrentInput {
            i_ab,
            theta,
            omega,
            i_dq_ref,
            dc_voltage: VDC,
            v_injection: Default::default(),
        })
    } else {
        foc.step(FocInput {
            i_ab,
            theta,
            omega,
            speed_ref: x * 3.0 - 400.0,
            dc_voltage: VDC,
            v_injection: Default::default(),
        })
    }
    .unwrap_or_else(|_| panic!("sample {k} is valid"))
}

/// At the configured 316 V the controller is the fixed-link one: these duties and voltages were
/// produced by it, to the last bit with the library's `sin_cos`; the series one (`Rotation::new`)
/// moves them by an ulp or two, hence the tolerances, a few hundred times smaller than anything a
/// change of the controller would show.
#[test]
fn configured_dc_voltage_gives_the_fixed_link_numbers() {
    let pinned = [
        (
            [0.45156319949363466, 0.040761109302424825, 0.9592388906975752],
            [-10.2040193066743, -167.56955260928498],
        ),
        (
            [0.6723130046162878, 0.04986947549260429, 0.9501305245073957],
            [36.300606305831295, -164.24604304072142],
        ),
        (
            [0.8142155626913312, 0.12154980589085401, 0.878450194109146],
            [66.19474520697378, -138.09093915246996],
        ),
        (
            [0.8255089962148024, 0.17449100378519755, 0.7553323825220906],
            [75.96583184488404, -105.97026073298906],
        ),
    ];
    let mut foc = FocController::new(FocConfig::chbeb2009()).unwrap();
    for (k, (duties, v)) in (0..).zip(pinned) {
        let out = pinned_sample(&mut foc, k);
        let (d, v_ab) = (out.duties().unwrap().to_array(), out.v_ab.unwrap());
        assert!(d.iter().zip(duties).all(|(a, b)| (a - b).abs() < 1e-13), "sample {k}: {d:?}");
        assert!((v_ab - AlphaBeta::new(v[0], v[1])).norm() < 1e-10, "sample {k}: {v_ab:?}");
    }
}

fn sample(i_dq_ref: Dq<f64>, dc_voltage: f64) -> CurrentSample<f64> {
    CurrentSample {
        i_ab: AlphaBeta::new(1.0, -0.5),
        theta: 0.8,
        omega: 400.0,
        i_dq_ref,
        dc_voltage,
        v_injection: Default::default(),
    }
}

/// The same command from another DC link: the voltage is the same, the duties scale with `1/Vdc`
/// (checked through the star winding: the pole voltages `d Vdc` give the command back), and the limit
/// is the circle of the sampled link.
#[test]
fn the_dc_link_is_taken_per_sample() {
    let config = FocConfig::chbeb2009();
    let nominal = CurrentController::new(&config).unwrap();
    let small = Dq::new(0.5, 2.0);
    let mut at_nominal = nominal;
    let reference = at_nominal.sample(&sample(small, VDC)).unwrap();
    for vdc in [150.0, 250.0, 316.0, 420.0] {
        let mut c = nominal;
        let cmd = c.sample(&sample(small, vdc)).unwrap();
        assert!(!cmd.voltage_limited);
        assert_eq!(cmd.v_ab, reference.v_ab, "the PI law does not depend on the link below the limit");
        let produced = pole_to_phase(cmd.actuation.duties().unwrap() * vdc).to_alpha_beta();
        let v = cmd.v_ab.unwrap();
        assert!((produced - v).norm() < 1e-9, "{vdc} V: {produced:?} vs {v:?}");

        let mut c = nominal;
        let cmd = c.sample(&sample(Dq::new(0.0, 200.0), vdc)).unwrap();
        let radius = config.modulation_limit * vdc / 3f64.sqrt();
        assert!(cmd.voltage_limited);
        assert!((cmd.v_ab.unwrap().norm() - radius).abs() < 1e-9, "{vdc} V");
        assert!((c.voltage_limit() - radius).abs() < 1e-9);
    }
}

#[test]
fn a_bad_dc_link_is_an_input_error() {
    let mut c = CurrentController::new(&FocConfig::chbeb2009()).unwrap();
    let before = c;
    for vdc in [0.0, -316.0, f64::NAN, f64::INFINITY] {
        let e = c.sample(&sample(Dq::new(0.0, 1.0), vdc)).unwrap_err();
        assert_eq!(
            (e.field, e.expected, e.kind()),
            ("dc_voltage", "finite and > 0", ErrorKind::InvalidInput)
        );
        assert!(e.to_string().contains("dc_voltage"));
        assert_eq!(c, before);
    }
}

/// Through `&mut` (the blanket impl) the controller's own dq PI is shared, and it runs the same as the
/// one `FocController::new` builds.
#[test]
fn a_borrowed_current_controller_runs_like_the_built_in_one() {
    let config = FocConfig::chbeb2009();
    let mut built_in = FocController::new(config).unwrap();
    let mut pi = CurrentController::new(&config).unwrap();
    {
        let mut borrowed = FocController::with_current_controller(config, &mut pi).unwrap();
        for k in 0..50 {
            assert_eq!(pinned_sample(&mut built_in, k), pinned_sample(&mut borrowed, k), "sample {k}");
        }
        assert_eq!(borrowed.tick(Abc::new(0.0, 0.0, 0.0), 1e-6), Ok(None));
        assert_eq!(borrowed.applied_voltage(), None);
    }
    assert_eq!(&pi, built_in.current_controller(), "the borrowed PI kept the state");
}

/// A current controller with failures of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Flaky {
    inner: CurrentController<f64>,
    fail: bool,
}

#[derive(Debug, PartialEq)]
enum FlakyError {
    Input(InputError),
    Tripped,
}

impl From<InputError> for FlakyError {
    fn from(e: InputError) -> Self {
        Self::Input(e)
    }
}

impl CurrentControlError for FlakyError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Input(e) => e.kind(),
            Self::Tripped => ErrorKind::Other,
        }
    }
}

impl CurrentControl<f64> for Flaky {
    type Error = FlakyError;
    fn sample(&mut self, s: &CurrentSample<f64>) -> Result<CurrentCommand<f64>, FlakyError> {
        if self.fail {
            return Err(FlakyError::Tripped);
        }
        Ok(self.inner.sample(s)?)
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// The controller's own inputs are checked before the current controller sees them (`From<InputError>`),
/// and when the current controller fails after the speed loop has run, the speed loop is put back.
#[test]
fn a_failing_current_controller_leaves_the_controller_untouched() {
    let config = FocConfig::chbeb2009();
    let flaky = Flaky { inner: CurrentController::new(&config).unwrap(), fail: false };
    let mut foc = FocController::with_current_controller(config, flaky).unwrap();
    let input = FocInput {
        i_ab: AlphaBeta::new(1.0, 2.0),
        theta: 0.3,
        omega: 50.0,
        speed_ref: 300.0,
        dc_voltage: VDC,
        v_injection: Default::default(),
    };
    foc.step(input).unwrap();
    let before = foc;
    let e = foc.step(FocInput { speed_ref: f64::NAN, ..input }).unwrap_err();
    assert!(matches!(e, FlakyError::Input(InputError { field: "speed_ref", .. })));
    assert_eq!(e.kind(), ErrorKind::InvalidInput);
    foc.current_controller_mut().fail = true;
    let before_trip = foc;
    assert_eq!(foc.step(input).unwrap_err(), FlakyError::Tripped);
    let current = CurrentInput {
        i_ab: input.i_ab,
        theta: 0.3,
        omega: 50.0,
        i_dq_ref: Dq::new(0.0, 3.0),
        dc_voltage: VDC,
        v_injection: Default::default(),
    };
    assert_eq!(foc.step_current(current).unwrap_err().kind(), ErrorKind::Other);
    assert_eq!(foc, before_trip, "neither the speed loop nor the current controller moved");
    foc.current_controller_mut().fail = false;
    assert_eq!(foc.speed_controller(), before.speed_controller());
    assert!(foc.step(input).is_ok());
}

/// The same above base speed with field weakening, where a speed sample also moves the weakener's trim
/// and region: a refused sample puts them back too.
#[test]
fn a_failing_current_controller_leaves_field_weakening_untouched() {
    let config = FocConfig::chbeb2009().with_field_weakening(Some(FieldWeakening::recommended()));
    let flaky = Flaky { inner: CurrentController::new(&config).unwrap(), fail: false };
    let mut foc = FocController::with_current_controller(config, flaky).unwrap();
    let input = |k: u32| FocInput {
        i_ab: AlphaBeta::new(-6.0, 9.0),
        theta: 0.01 * f64::from(k),
        omega: 2400.0,
        speed_ref: 2600.0,
        dc_voltage: 250.0,
        v_injection: Default::default(),
    };
    let mut weakened = false;
    for k in 0..200 {
        let out = foc.step(input(k)).unwrap();
        weakened |= out.field_weakening.is_some_and(|s| s.region != OperatingRegion::Base);
        foc.current_controller_mut().fail = true;
        let before = foc;
        assert_eq!(foc.step(input(k)).unwrap_err(), FlakyError::Tripped);
        assert_eq!(foc, before, "sample {k}");
        foc.current_controller_mut().fail = false;
    }
    assert!(weakened, "the run never left the base region");
}
