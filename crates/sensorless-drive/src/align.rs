//! The alignment start: how the drive finds the angle of a rotor the pulse test cannot read (a
//! surface-magnet rotor, `Ld ≈ Lq`, has no saliency to read it from).
//!
//! Instead of reading the angle, the drive sets it. In current mode, through the FOC current loop at
//! zero speed, a current vector of amplitude `I` is ramped up while it turns from `θa + 90°` to `θa`,
//! and held at `θa`: the magnet's torque `1.5 np ψf I sin(θa − θ)` turns the rotor until its d axis lies
//! along the current. The turn of the vector during the ramp leaves no rotor at the unstable point
//! (a rotor 180° from a fixed vector feels no torque). The rotor may turn by up to ±180° electrical on
//! the way, by design.
//!
//! A surface-magnet rotor on its bearings is hardly damped: held by a constant current it would swing
//! about `θa` for seconds. So the q current damps it: the rotor's speed is read from the q voltage the
//! current loop needs against the back-EMF, `ω̂ = (vq − Rs iq − ωv Ld id) / ψf` (`ωv` the turning
//! speed of the vector), and `iq = −kd ω̂` (at most `I`) brakes it, with `kd` chosen for a damping
//! ratio of 0.7 on the motor's inertia. After the hold the rotor must be still (`|ω̂|` below
//! [`AlignmentSettings::still_speed`]); the hold is extended up to twice its length to get there. A
//! last stretch at zero current lets the winding discharge, and the estimator is seeded at `θa`.
//!
//! [`Alignment`] is driven one control period at a time with the drive's own controller, so it runs
//! the same on hardware; the drive runs it as its align phase when
//! [`DriveSettings::alignment`](crate::DriveSettings::alignment) is set.

use foc_controller::{CurrentControl, FocController, FocOutput, InputError};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::check;
use pmsm_model::frames::{Abc, Dq};
use pmsm_model::params::MotorParams;

use crate::current_mode;
use crate::fault::FaultReason;
use crate::model::Scalar;

/// How the alignment start runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignmentSettings<T> {
    /// Amplitude `I` of the aligning current (A), at most the controller's current limit.
    pub current: T,
    /// Time the current takes to rise to `I` while the vector turns onto `angle` (s).
    pub ramp: T,
    /// Time the current is held at `angle` (s); extended up to twice this until the rotor is still.
    pub hold: T,
    /// The electrical angle `θa` the rotor is turned to (rad).
    pub angle: T,
    /// Standard deviation the estimator is seeded with (rad, electrical).
    pub seed_sigma: T,
    /// Estimated electrical speed (rad/s) below which the rotor counts as still.
    pub still_speed: T,
}

impl<T: Scalar> AlignmentSettings<T> {
    /// Half the current limit `max_current` (A), a 50 ms ramp, a 100 ms hold, at `θa = 0`, seeded with
    /// 3° of uncertainty, still below 5 rad/s electrical.
    ///
    /// ```
    /// let a = sensorless_drive::AlignmentSettings::<f64>::for_current_limit(16.0);
    /// assert_eq!(a.current, 8.0);
    /// assert!(a.validate(16.0).is_ok());
    /// ```
    pub fn for_current_limit(max_current: T) -> Self {
        Self {
            current: T::of(0.5) * max_current,
            ramp: T::of(0.05),
            hold: T::of(0.1),
            angle: T::zero(),
            seed_sigma: T::of(3.0_f64.to_radians()),
            still_speed: T::of(5.0),
        }
    }

    /// Checks the settings against the current limit `max_current` (A); the error names the field.
    ///
    /// ```
    /// let mut a = sensorless_drive::AlignmentSettings::<f64>::for_current_limit(16.0);
    /// a.hold = -1.0;
    /// assert_eq!(a.validate(16.0).unwrap_err().field, "hold");
    /// ```
    ///
    /// # Errors
    /// `current` outside `(0, max_current]`, `ramp` outside `[0, 1]` s, `hold` outside `(0, 5]` s,
    /// `angle` not finite, `seed_sigma` outside `(0, π]`, `still_speed` not finite and positive.
    pub fn validate(&self, max_current: T) -> Result<(), FieldError> {
        check("current", self.current, |i| i > T::zero() && i <= max_current, "in (0, max_current] A")?;
        check("ramp", self.ramp, |s| s >= T::zero() && s <= T::one(), "in [0, 1] s")?;
        check("hold", self.hold, |s| s > T::zero() && s <= T::of(5.0), "in (0, 5] s")?;
        check("angle", self.angle, |_| true, "finite (rad)")?;
        check(
            "seed_sigma",
            self.seed_sigma,
            |s| s > T::zero() && s <= T::of(core::f64::consts::PI),
            "in (0, pi] rad",
        )?;
        check("still_speed", self.still_speed, |w| w > T::zero(), "finite and > 0 rad/s")?;
        Ok(())
    }
}

/// What an alignment did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignmentReport<T> {
    /// The angle the rotor was turned to and the estimator is seeded at (rad).
    pub angle: T,
    /// The aligning current (A).
    pub current: T,
    /// The time it took, discharge included (s).
    pub duration: T,
    /// The estimated electrical speed at the end of the hold (rad/s).
    pub residual_speed: T,
    /// Whether the rotor was still (below [`AlignmentSettings::still_speed`]) at the end of the hold;
    /// `false` when the extended hold ran out first.
    pub settled: bool,
}

/// The stages of an alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Ramp,
    Hold,
    Discharge,
    Done,
}

/// An alignment in progress (see the module documentation): call [`step`](Self::step) once per control
/// period with the drive's controller until it [`is_complete`](Self::is_complete), then read the
/// [`report`](Self::report).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment<T> {
    settings: AlignmentSettings<T>,
    ts: T,
    overcurrent: T,
    rs: T,
    ld: T,
    psi_f: T,
    /// Damping gain (A per electrical rad/s).
    kd: T,
    stage: Stage,
    /// Samples in the current stage.
    k: usize,
    /// Samples in all.
    total: usize,
    ramp_samples: usize,
    hold_samples: usize,
    discharge_samples: usize,
    /// The filtered speed estimate (electrical rad/s).
    omega: T,
    /// The q voltage and currents of the last period (V, A), and the vector's turning speed then.
    last: Option<(T, Dq<T>, T)>,
    report: Option<AlignmentReport<T>>,
}

impl<T: Scalar> Alignment<T> {
    /// An alignment of the rotor of `motor` at control period `sample_time` (s), tripping above
    /// `overcurrent` amperes of phase current. The current is checked against the controller's limit
    /// when the drive is built ([`AlignmentSettings::validate`]).
    ///
    /// # Errors
    /// `settings.*` (against an unlimited current), `sample_time` or `overcurrent` not finite and
    /// positive.
    pub fn new(
        settings: AlignmentSettings<T>,
        motor: &MotorParams<T>,
        sample_time: T,
        overcurrent: T,
    ) -> Result<Self, FieldError> {
        settings.validate(T::infinity()).map_err(|e| e.within("settings"))?;
        check("sample_time", sample_time, |t| t > T::zero(), "finite and > 0 s")?;
        check("overcurrent", overcurrent, |i| i > T::zero(), "finite and > 0 A")?;
        let n = |t: T| Float::ceil(t / sample_time - T::of(1e-9)).to_f64().max(0.0) as usize;
        let np = motor.np();
        let psi_f = motor.psi_f();
        // Stiffness about θa (N m per mechanical rad) and the gain for a damping ratio of 0.7: the q
        // current's torque per electrical rad/s is 1.5 np ψf kd np per mechanical rad/s.
        let torque_per_amp = T::of(1.5) * np * psi_f;
        let stiffness = torque_per_amp * settings.current * np;
        let kd = T::of(1.4) * Float::sqrt(stiffness * motor.inertia()) / (torque_per_amp * np);
        Ok(Self {
            settings,
            ts: sample_time,
            overcurrent,
            rs: motor.rs(),
            ld: motor.ld(),
            psi_f,
            kd,
            stage: Stage::Ramp,
            k: 0,
            total: 0,
            ramp_samples: n(settings.ramp),
            hold_samples: n(settings.hold).max(1),
            discharge_samples: n(T::of(0.01)).max(1),
            omega: T::zero(),
            last: None,
            report: None,
        })
    }

    /// The same alignment with the damping gain `kd` (A of q current per electrical rad/s of the
    /// speed estimate) in place of the one chosen from the motor's `ψf` and inertia: for a motor whose
    /// inertia is not known yet (commissioning), where the gain follows from the winding instead.
    ///
    /// ```
    /// use sensorless_drive::{Alignment, AlignmentSettings};
    /// let motor = pmsm_model::params::MotorParams::<f64>::chbeb2009();
    /// let a = Alignment::new(AlignmentSettings::for_current_limit(15.0), &motor, 500e-6, 18.0).unwrap();
    /// assert!(!a.with_damping(0.05).is_complete());
    /// ```
    #[must_use]
    pub fn with_damping(mut self, kd: T) -> Self {
        self.kd = kd;
        self
    }

    /// The angle the rotor is turned to (rad).
    pub fn angle(&self) -> T {
        self.settings.angle
    }

    /// The settings.
    pub fn settings(&self) -> &AlignmentSettings<T> {
        &self.settings
    }

    /// Whether the alignment is over: the estimator may be seeded at [`angle`](Self::angle).
    pub fn is_complete(&self) -> bool {
        self.stage == Stage::Done
    }

    /// Whether the first period has been driven.
    pub fn has_started(&self) -> bool {
        self.total > 0
    }

    /// The result, once complete.
    pub fn report(&self) -> Option<&AlignmentReport<T>> {
        self.report.as_ref()
    }

    /// The filtered estimate of the rotor's electrical speed (rad/s).
    pub fn speed(&self) -> T {
        self.omega
    }

    /// The vector's angle, amplitude and turning speed (rad, A, rad/s) at the current sample.
    fn vector(&self) -> (T, T, T) {
        let a = self.settings.angle;
        let i = self.settings.current;
        match self.stage {
            Stage::Ramp if self.ramp_samples > 0 => {
                let n = T::of(self.ramp_samples as f64);
                let x = T::of(self.k as f64) / n;
                let quarter = T::of(core::f64::consts::FRAC_PI_2);
                (a + quarter * (T::one() - x), i * x, -quarter / (n * self.ts))
            }
            Stage::Ramp | Stage::Hold => (a, i, T::zero()),
            Stage::Discharge | Stage::Done => (a, T::zero(), T::zero()),
        }
    }

    /// One control period with the measured phase currents `i_abc` (A) and DC-link voltage
    /// `dc_voltage` (V), through the current loop of `foc`: the controller's output for the coming
    /// period, or `None` once the alignment is complete (hold zero voltage).
    ///
    /// # Errors
    /// [`FaultReason::Overcurrent`] or [`FaultReason::InvalidSample`] for the measured currents, and
    /// [`FaultReason::Controller`] for an input the controller refuses. After an error the machine
    /// should be held at zero voltage.
    pub fn step<C>(
        &mut self,
        foc: &mut FocController<T, C>,
        i_abc: Abc<T>,
        dc_voltage: T,
    ) -> Result<Option<FocOutput<T>>, FaultReason<T>>
    where
        C: CurrentControl<T>,
        C::Error: From<InputError>,
    {
        if self.is_complete() {
            return Ok(None);
        }
        // The rotor's speed from the q voltage of the period that just ended (see the module docs),
        // filtered over about 5 ms.
        if let Some((v_q, i, turning)) = self.last {
            let raw = (v_q - self.rs * i.q - turning * self.ld * i.d) / self.psi_f;
            if Float::is_finite(raw) {
                let alpha = Float::min(self.ts / T::of(5e-3), T::one());
                self.omega = self.omega + alpha * (raw - self.omega);
            }
        }
        let (theta, amplitude, turning) = self.vector();
        let damping = match self.stage {
            Stage::Ramp | Stage::Hold => {
                let limit = Float::max(amplitude, T::of(0.25) * self.settings.current);
                Float::max(Float::min(-self.kd * self.omega, limit), -limit)
            }
            _ => T::zero(),
        };
        let i_dq_ref = Dq::new(amplitude, damping);
        let out = current_mode::step(foc, i_abc, dc_voltage, self.overcurrent, theta, i_dq_ref)?.out;
        self.last = out.v_dq.map(|v| (v.q, out.i_dq, turning));
        self.k += 1;
        self.total += 1;
        self.advance();
        Ok(Some(out))
    }

    /// Moves to the next stage when this one is over.
    fn advance(&mut self) {
        match self.stage {
            Stage::Ramp if self.k >= self.ramp_samples => {
                self.stage = Stage::Hold;
                self.k = 0;
            }
            Stage::Hold if self.k >= self.hold_samples => {
                let settled = Float::abs(self.omega) < self.settings.still_speed;
                if settled || self.k >= 2 * self.hold_samples {
                    self.report = Some(AlignmentReport {
                        angle: self.settings.angle,
                        current: self.settings.current,
                        duration: T::zero(),
                        residual_speed: self.omega,
                        settled,
                    });
                    self.stage = Stage::Discharge;
                    self.k = 0;
                }
            }
            Stage::Discharge if self.k >= self.discharge_samples => {
                self.stage = Stage::Done;
                let duration = T::of(self.total as f64) * self.ts;
                if let Some(r) = &mut self.report {
                    r.duration = duration;
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Drive, DriveSettings, PhaseKind};
    use pmsm_model::params::MotorSpec;

    /// The surface-magnet preset's motor on the built-in drive's settings, with the alignment start.
    fn spm() -> DriveSettings<f64> {
        let mut s = DriveSettings::<f64>::chbeb2009();
        s.motor = MotorParams::new(MotorSpec { ld: 5.8e-3, lq: 6.0e-3, ..s.motor.spec() }).unwrap();
        s.injection = None;
        s.catch = None;
        s.alignment = Some(AlignmentSettings::for_current_limit(s.foc.max_current));
        s
    }

    #[test]
    fn settings_are_checked_by_field() {
        let ok = spm();
        assert!(ok.validate().is_ok());
        // Without the alignment the pulse test refuses the motor.
        assert_eq!(DriveSettings { alignment: None, ..ok }.validate().unwrap_err().field, "motor.lq");
        let with = |a: AlignmentSettings<f64>| DriveSettings { alignment: Some(a), ..ok };
        let a = ok.alignment.unwrap();
        for (bad, field) in [
            (AlignmentSettings { current: 0.0, ..a }, "alignment.current"),
            (AlignmentSettings { current: 2.0 * ok.foc.max_current, ..a }, "alignment.current"),
            (AlignmentSettings { ramp: f64::NAN, ..a }, "alignment.ramp"),
            (AlignmentSettings { hold: 0.0, ..a }, "alignment.hold"),
            (AlignmentSettings { angle: f64::INFINITY, ..a }, "alignment.angle"),
            (AlignmentSettings { seed_sigma: -1.0, ..a }, "alignment.seed_sigma"),
            (AlignmentSettings { still_speed: 0.0, ..a }, "alignment.still_speed"),
        ] {
            assert_eq!(with(bad).validate().unwrap_err().field, field);
        }
        let injecting = DriveSettings { injection: Some(crate::InjectionSettings::chbeb2009()), ..ok };
        assert_eq!(injecting.validate().unwrap_err().field, "injection");
    }

    #[test]
    fn the_drive_starts_in_the_align_phase_and_may_still_be_seeded() {
        let mut d = Drive::new(spm()).unwrap();
        assert_eq!(d.phase(), PhaseKind::Align);
        d.seed(0.5, 0.05).unwrap();
        assert_eq!(d.phase(), PhaseKind::Run);
    }

    #[test]
    fn a_bad_sample_in_the_align_phase_is_a_fault() {
        let mut d = Drive::new(spm()).unwrap();
        let s = crate::Sample { dc_voltage: f64::NAN, dt: 500e-6, ..crate::Sample::default() };
        assert_eq!(d.step(&s).phase, PhaseKind::Fault);
        let mut d = Drive::new(spm()).unwrap();
        let s = crate::Sample {
            currents: Abc::new(f64::NAN, 0.0, 0.0),
            dc_voltage: 316.0,
            dt: 500e-6,
            ..crate::Sample::default()
        };
        assert_eq!(d.step(&s).phase, PhaseKind::Fault);
        assert!(d.seed(0.0, 0.1).is_err());
    }
}
