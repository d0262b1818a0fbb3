//! `sl_sample_t` and `sl_output_t`: the core's [`Sample`] and [`Output`] as flat C structs of words,
//! and the conversions between them. Options and enums become a code plus the fields that code gives
//! meaning to; a field without meaning at this step holds 0 (commands) or NaN (telemetry not known).

use pmsm_model::frames::Abc;
use pulse_position::ProbeErrorKind;
use sensorless_drive::{Command, Event, FaultReason, Output, PulseResponse, Sample};

use crate::codes::*;
use crate::layout::c_struct;

c_struct! {
    /// What the board measured at a sampling instant (`sl_sample_t`), the core's [`Sample`].
    #[derive(Default)]
    pub struct SlSample as "sl_sample_t" {
        /// Phase a current (A).
        pub i_a: f32,
        /// Phase b current (A).
        pub i_b: f32,
        /// Phase c current (A).
        pub i_c: f32,
        /// DC-link voltage (V).
        pub dc_voltage: f32,
        /// Time since the previous step (s): `Ts`, or the pulse and its decay after `SL_COMMAND_PULSE`.
        pub dt: f32,
        /// Non-zero while the power stage's fault input (gate-driver trip) is active.
        pub fault_input: u32,
        /// The answer to the last `SL_COMMAND_PULSE`: `SL_PULSE_NONE`, `SL_PULSE_APPLIED` or
        /// `SL_PULSE_FAILED`.
        pub pulse_status: u32,
        /// Phase a current at the end of the pulse (A), when applied.
        pub pulse_peak_a: f32,
        /// Phase b current at the end of the pulse (A), when applied.
        pub pulse_peak_b: f32,
        /// Phase c current at the end of the pulse (A), when applied.
        pub pulse_peak_c: f32,
        /// Time the current took to decay after the pulse (s), when applied.
        pub pulse_decay_time: f32,
        /// Why the pulse failed (`SL_PROBE_*`), when failed.
        pub pulse_failure: u32,
    }
}

c_struct! {
    /// What the power stage must do until the next step, and what the drive did (`sl_output_t`): the
    /// core's [`Output`] and the drive's current fault.
    #[derive(Default)]
    pub struct SlOutput as "sl_output_t" {
        /// `SL_COMMAND_*`.
        pub command: u32,
        /// Upper-switch duty of leg a in `[0, 1]` (`SL_COMMAND_DUTIES`; 0 otherwise).
        pub duty_a: f32,
        /// Upper-switch duty of leg b.
        pub duty_b: f32,
        /// Upper-switch duty of leg c.
        pub duty_c: f32,
        /// Switch state of the test pulse, `0bC1C2C3` with C1 = leg a (`SL_COMMAND_PULSE`; 0 otherwise).
        pub pulse_vector: u32,
        /// How long to apply the pulse (s).
        pub pulse_duration: f32,
        /// Longest time the current may take to decay after it (s).
        pub pulse_decay_timeout: f32,
        /// The phase after this step (`SL_PHASE_*`).
        pub phase: u32,
        /// What happened at this step (`SL_EVENT_*`).
        pub event: u32,
        /// The fault (`SL_FAULT_*`) that stopped the drive at this step; `SL_FAULT_NONE` at every
        /// other step.
        pub fault: u32,
        /// The fault the drive is stopped by after this step (`SL_FAULT_NONE` outside the fault phase).
        pub active_fault: u32,
        /// Estimated electrical angle of the d axis (rad, `[0, 2π)`).
        pub theta: f32,
        /// Estimated electrical speed (rad/s).
        pub omega: f32,
        /// Normalised innovation squared of this sample (NaN when the estimator gave none).
        pub nis: f32,
        /// Measured current, α (A).
        pub i_alpha: f32,
        /// Measured current, β (A).
        pub i_beta: f32,
        /// Measured current in the estimated rotor frame, d (A).
        pub i_d: f32,
        /// Measured current in the estimated rotor frame, q (A).
        pub i_q: f32,
        /// Current reference, d (A).
        pub i_d_ref: f32,
        /// Current reference, q (A).
        pub i_q_ref: f32,
        /// Mean α voltage commanded for the coming period (V; NaN when not known now).
        pub v_alpha: f32,
        /// Mean β voltage commanded for the coming period (V; NaN when not known now).
        pub v_beta: f32,
    }
}

/// The pulse failures by their codes.
const PROBE_FAILURES: [(u32, ProbeErrorKind); 5] = [
    (SL_PROBE_OVERCURRENT, ProbeErrorKind::Overcurrent),
    (SL_PROBE_DECAY_TIMEOUT, ProbeErrorKind::DecayTimeout),
    (SL_PROBE_HARDWARE, ProbeErrorKind::Hardware),
    (SL_PROBE_INVALID_REQUEST, ProbeErrorKind::InvalidRequest),
    (SL_PROBE_OTHER, ProbeErrorKind::Other),
];

/// A code of an `sl_sample_t` that names nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidCode {
    /// The field (`pulse_status`, `pulse_failure`).
    pub field: &'static str,
    /// The code given.
    pub value: u32,
}

impl TryFrom<&SlSample> for Sample<f32> {
    type Error = InvalidCode;

    fn try_from(s: &SlSample) -> Result<Self, InvalidCode> {
        let pulse = match s.pulse_status {
            SL_PULSE_NONE => None,
            SL_PULSE_APPLIED => Some(PulseResponse::Applied {
                peak: Abc::new(s.pulse_peak_a, s.pulse_peak_b, s.pulse_peak_c),
                decay_time: s.pulse_decay_time,
            }),
            SL_PULSE_FAILED => {
                let kind = PROBE_FAILURES.iter().find(|(c, _)| *c == s.pulse_failure).map(|(_, k)| *k);
                Some(PulseResponse::Failed(
                    kind.ok_or(InvalidCode { field: "pulse_failure", value: s.pulse_failure })?,
                ))
            }
            value => return Err(InvalidCode { field: "pulse_status", value }),
        };
        Ok(Sample {
            currents: Abc::new(s.i_a, s.i_b, s.i_c),
            dc_voltage: s.dc_voltage,
            dt: s.dt,
            pulse,
            fault_input: s.fault_input != 0,
        })
    }
}

impl From<&Sample<f32>> for SlSample {
    /// The sample as C passes it (for recording what a Rust caller gave the core).
    fn from(s: &Sample<f32>) -> Self {
        let base = Self {
            i_a: s.currents.a,
            i_b: s.currents.b,
            i_c: s.currents.c,
            dc_voltage: s.dc_voltage,
            dt: s.dt,
            fault_input: u32::from(s.fault_input),
            ..Self::default()
        };
        match s.pulse {
            None => base,
            Some(PulseResponse::Applied { peak, decay_time }) => Self {
                pulse_status: SL_PULSE_APPLIED,
                pulse_peak_a: peak.a,
                pulse_peak_b: peak.b,
                pulse_peak_c: peak.c,
                pulse_decay_time: decay_time,
                ..base
            },
            Some(PulseResponse::Failed(kind)) => Self {
                pulse_status: SL_PULSE_FAILED,
                // `ProbeErrorKind` is non-exhaustive: a kind added later is reported as "other".
                pulse_failure: PROBE_FAILURES
                    .iter()
                    .find(|(_, k)| *k == kind)
                    .map_or(SL_PROBE_OTHER, |(c, _)| *c),
                ..base
            },
        }
    }
}

impl SlOutput {
    /// The C form of a step's output; `active_fault` is the drive's fault after the step
    /// ([`Drive::fault`](sensorless_drive::Drive::fault)).
    pub fn new(out: &Output<f32>, active_fault: Option<&FaultReason<f32>>) -> Self {
        let code = |f: Option<&FaultReason<f32>>| f.map_or(SL_FAULT_NONE, |f| u32::from(f.code()));
        let t = &out.telemetry;
        let v_ab = t.v_ab.map_or((f32::NAN, f32::NAN), |v| (v.alpha, v.beta));
        let base = Self {
            phase: out.phase as u32,
            event: match out.event {
                None => SL_EVENT_NONE,
                Some(Event::Detected(_)) => SL_EVENT_DETECTED,
                Some(Event::Commissioned(_)) => SL_EVENT_COMMISSIONED,
                Some(Event::Seeded(_)) => SL_EVENT_SEEDED,
                Some(Event::Restarted) => SL_EVENT_RESTARTED,
                Some(Event::Motion(_)) => SL_EVENT_MOTION,
                Some(Event::Aligned(_)) => SL_EVENT_ALIGNED,
            },
            fault: code(out.fault.as_ref()),
            active_fault: code(active_fault),
            theta: t.estimate.theta,
            omega: t.estimate.omega,
            nis: t.estimate.nis.unwrap_or(f32::NAN),
            i_alpha: t.i_ab.alpha,
            i_beta: t.i_ab.beta,
            i_d: t.i_dq.d,
            i_q: t.i_dq.q,
            i_d_ref: t.i_dq_ref.d,
            i_q_ref: t.i_dq_ref.q,
            v_alpha: v_ab.0,
            v_beta: v_ab.1,
            ..Self::default()
        };
        match out.command {
            Command::Disable => Self { command: SL_COMMAND_DISABLE, ..base },
            Command::Duties(d) => {
                Self { command: SL_COMMAND_DUTIES, duty_a: d.a, duty_b: d.b, duty_c: d.c, ..base }
            }
            Command::Switching => Self { command: SL_COMMAND_SWITCHING, ..base },
            Command::Pulse(p) => Self {
                command: SL_COMMAND_PULSE,
                pulse_vector: u32::from(p.vector.bits()),
                pulse_duration: p.duration,
                pulse_decay_timeout: p.decay_timeout,
                ..base
            },
            Command::Resync => Self { command: SL_COMMAND_RESYNC, ..base },
            Command::Short { duration, decay_timeout } => Self {
                command: SL_COMMAND_SHORT,
                pulse_vector: 0,
                pulse_duration: duration,
                pulse_decay_timeout: decay_timeout,
                ..base
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_model::frames::{AlphaBeta, Dq};
    use pulse_position::{PulseRequest, SwitchVector};
    use sensorless_drive::{Estimate, PhaseKind, Telemetry};

    fn sample(pulse: Option<PulseResponse<f32>>) -> Sample<f32> {
        Sample {
            currents: Abc::new(1.0, -0.25, -0.75),
            dc_voltage: 316.0,
            dt: 500e-6,
            pulse,
            fault_input: true,
        }
    }

    #[test]
    fn samples_round_trip_through_the_c_form() {
        let applied = PulseResponse::Applied { peak: Abc::new(3.0, -1.0, -2.0), decay_time: 42e-6 };
        let mut cases = vec![sample(None), sample(Some(applied))];
        cases.extend(PROBE_FAILURES.iter().map(|(_, k)| sample(Some(PulseResponse::Failed(*k)))));
        for s in cases {
            assert_eq!(Sample::try_from(&SlSample::from(&s)), Ok(s));
        }
        let failed = SlSample::from(&sample(Some(PulseResponse::Failed(ProbeErrorKind::DecayTimeout))));
        assert_eq!((failed.pulse_status, failed.pulse_failure), (SL_PULSE_FAILED, SL_PROBE_DECAY_TIMEOUT));
    }

    #[test]
    fn codes_that_name_nothing_are_refused() {
        let bad_status = SlSample { pulse_status: 3, ..SlSample::default() };
        assert_eq!(Sample::try_from(&bad_status), Err(InvalidCode { field: "pulse_status", value: 3 }));
        let bad_kind = SlSample { pulse_status: SL_PULSE_FAILED, pulse_failure: 0, ..SlSample::default() };
        assert_eq!(Sample::try_from(&bad_kind), Err(InvalidCode { field: "pulse_failure", value: 0 }));
        // The failure kind means nothing unless the pulse failed.
        let ignored = SlSample { pulse_failure: 99, ..SlSample::default() };
        assert_eq!(Sample::try_from(&ignored).map(|s| s.pulse), Ok(None));
    }

    #[test]
    fn an_output_keeps_every_value_and_marks_what_is_unknown() {
        let telemetry = Telemetry {
            estimate: Estimate { theta: 1.0, omega: 2.0, nis: None },
            i_ab: AlphaBeta::new(3.0, 4.0),
            i_dq: Dq::new(5.0, 6.0),
            i_dq_ref: Dq::new(7.0, 8.0),
            v_ab: None,
        };
        let request = PulseRequest { vector: SwitchVector::V011, duration: 30e-6, decay_timeout: 2e-3 };
        let out = Output {
            command: Command::Pulse(request),
            phase: PhaseKind::Detect,
            event: Some(Event::Restarted),
            fault: None,
            telemetry,
        };
        let c = SlOutput::new(&out, None);
        let expected = SlOutput {
            command: SL_COMMAND_PULSE,
            pulse_vector: 0b011,
            pulse_duration: 30e-6,
            pulse_decay_timeout: 2e-3,
            phase: SL_PHASE_DETECT,
            event: SL_EVENT_RESTARTED,
            theta: 1.0,
            omega: 2.0,
            nis: f32::NAN,
            i_alpha: 3.0,
            i_beta: 4.0,
            i_d: 5.0,
            i_q: 6.0,
            i_d_ref: 7.0,
            i_q_ref: 8.0,
            v_alpha: f32::NAN,
            v_beta: f32::NAN,
            ..SlOutput::default()
        };
        assert_eq!(words(&c), words(&expected));

        let trip = FaultReason::HardwareTrip;
        let duties = Output {
            command: Command::Duties(Abc::new(0.25, 0.5, 0.75)),
            phase: PhaseKind::Fault,
            event: None,
            fault: Some(trip),
            telemetry: Telemetry { v_ab: Some(AlphaBeta::new(-1.0, 1.0)), ..telemetry },
        };
        let c = SlOutput::new(&duties, Some(&trip));
        assert_eq!((c.command, c.duty_a, c.duty_b, c.duty_c), (SL_COMMAND_DUTIES, 0.25, 0.5, 0.75));
        assert_eq!(
            (c.fault, c.active_fault, c.phase),
            (SL_FAULT_HARDWARE_TRIP, SL_FAULT_HARDWARE_TRIP, SL_PHASE_FAULT)
        );
        assert_eq!((c.v_alpha, c.v_beta, c.pulse_vector), (-1.0, 1.0, 0));
    }

    fn words(o: &SlOutput) -> Vec<u32> {
        let mut w = Vec::new();
        crate::CStruct::for_each_word(o, &mut |_, x| w.push(x));
        w
    }
}
