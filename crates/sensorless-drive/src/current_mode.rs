//! One control period of a phase that drives the current loop itself, at an angle it chooses and zero
//! speed: the resistance measurement, the commissioning staircase and the alignment. Each keeps its own
//! schedule of references; this is what they share: the overcurrent check on the measured currents,
//! the loop's step, and the dq voltage of the period.

use foc_controller::seams::CurrentControlError;
use foc_controller::{CurrentControl, CurrentInput, FocController, FocOutput, InputError};
use pmsm_model::frames::{Abc, Dq, Rotation};

use crate::fault::FaultReason;
use crate::model::Scalar;
use crate::protection::current_fault;

/// The controller's output for the coming period, and the dq voltage (V, along the period's angle):
/// the controller's mean voltage for the coming period when it knows it (duty controllers), otherwise
/// the mean it applied over the period that just ended; `None` when it knows neither.
pub(crate) struct Held<T> {
    pub(crate) out: FocOutput<T>,
    pub(crate) v_dq: Option<Dq<T>>,
}

/// Checks the measured phase currents `i_abc` (A) against `overcurrent` (A), then steps `foc`'s current
/// loop towards `i_dq_ref` along the electrical angle `theta` at zero speed on the link `dc_voltage` (V).
pub(crate) fn step<T, C>(
    foc: &mut FocController<T, C>,
    i_abc: Abc<T>,
    dc_voltage: T,
    overcurrent: T,
    theta: T,
    i_dq_ref: Dq<T>,
) -> Result<Held<T>, FaultReason<T>>
where
    T: Scalar,
    C: CurrentControl<T>,
    C::Error: From<InputError>,
{
    if let Some(reason) = current_fault(i_abc, overcurrent) {
        return Err(reason);
    }
    let applied_before = foc.current_controller().applied_voltage();
    let input = CurrentInput {
        i_ab: i_abc.to_alpha_beta(),
        theta,
        omega: T::zero(),
        i_dq_ref,
        dc_voltage,
        v_injection: Dq::default(),
    };
    let out = foc.step_current(input).map_err(|e| FaultReason::Controller(e.kind()))?;
    let v_dq = out.v_dq.or_else(|| applied_before.map(|v| Rotation::new(theta).park(v)));
    Ok(Held { out, v_dq })
}
