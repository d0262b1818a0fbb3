//! A register-level mock board: what a port of the drive to a microcontroller implements, with the
//! registers of a centre-aligned PWM timer and a 12-bit ADC standing in for the peripherals, and the
//! `pmsm-model` plant behind them. `docs/porting.md` walks through it.
#![allow(dead_code)]

use core::convert::Infallible;

use pmsm_model::frames::Abc;
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::{SimProbe, SimProbeError};
use pulse_position::{PhaseCurrents, Probe, SwitchVector};
use sensorless_drive::{Measurement, PowerStage};

/// Timer period in counts: a 170 MHz timer counting up and down at 5 kHz.
pub(crate) const ARR: u16 = 17_000;
/// ADC mid-scale: 0 A reads 2048 counts.
pub(crate) const ADC_ZERO: i32 = 2048;
/// Amperes per ADC count (±20 A over 12 bits).
pub(crate) const AMPS_PER_COUNT: f32 = 40.0 / 4096.0;
/// Volts per count of the DC-link channel (a 1:200 divider on a 3.3 V, 12-bit ADC).
pub(crate) const VOLTS_PER_COUNT: f32 = 3.3 / 4096.0 * 200.0;

/// What the firmware sees of its microcontroller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Registers {
    /// Capture/compare registers of the three legs (upper switch on while the counter is below).
    pub(crate) ccr: [u16; 3],
    /// Main output enable: gates driven when set.
    pub(crate) moe: bool,
    /// The latest conversions: phase currents a, b, c and the DC link.
    pub(crate) adc: [u16; 4],
    /// The gate driver's fault pin.
    pub(crate) fault_pin: bool,
}

/// The board: registers, and the plant the registers drive.
pub(crate) struct MockBoard {
    pub(crate) regs: Registers,
    plant: SimProbe<f64, SaturatingD<f64>>,
    inverter: InverterParams<f64>,
    /// The sensor's analogue front end (noise, gain) before the ADC quantises it.
    front_end: CurrentSensor<f64>,
    /// Register writes, to check what the drive did.
    pub(crate) writes: usize,
}

impl MockBoard {
    /// The Table III motor at rest at `angle` (electrical rad), 316 V link, 20 mA rms of front-end noise.
    pub(crate) fn new(angle: f64, seed: u64) -> Self {
        let p = MotorParams::chbeb2009();
        let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Free);
        sim.set_angle(angle);
        // The ADC quantises below; the front end only adds noise.
        let analogue = CurrentSensorSpec { adc_bits: 0, ..CurrentSensorSpec::adc12(0.02) };
        let mut board = Self {
            regs: Registers::default(),
            plant: SimProbe::new(sim, 316.0),
            inverter: InverterParams::chbeb2009(),
            front_end: CurrentSensor::new(analogue, seed).expect("valid sensor"),
            writes: 0,
        };
        board.convert();
        board
    }

    /// The plant (for the test's checks only: the drive never sees it).
    pub(crate) fn plant(&self) -> &Simulator<f64, SaturatingD<f64>> {
        self.plant.simulator()
    }

    /// The ADC conversions the timer triggers at the carrier's centre.
    fn convert(&mut self) {
        let i = self.front_end.measure(self.plant.simulator().currents());
        let count = |x: f64| (ADC_ZERO + (x as f32 / AMPS_PER_COUNT).round() as i32).clamp(0, 4095) as u16;
        let vdc = (316.0 / VOLTS_PER_COUNT).round() as u16;
        self.regs.adc = [count(i.a), count(i.b), count(i.c), vdc];
    }

    /// One control period of the hardware: the timer runs `Ts` with the compare registers, then the
    /// ADC converts.
    pub(crate) fn run_period(&mut self, ts: f64) {
        if self.regs.moe {
            let d = |k: usize| f64::from(self.regs.ccr[k]) / f64::from(ARR);
            let inverter = self.inverter;
            self.plant.simulator_mut().step_pwm(
                Abc::new(d(0), d(1), d(2)),
                &inverter,
                PwmMode::Switching,
                ts,
            );
        } else {
            // Gates off: below the rectifying speed the diodes carry no current.
            self.plant.hold_off(ts);
        }
        self.convert();
    }
}

impl PowerStage<f32> for MockBoard {
    type Error = Infallible;

    fn measure(&mut self) -> Result<Measurement<f32>, Infallible> {
        let amps = |raw: u16| (i32::from(raw) - ADC_ZERO) as f32 * AMPS_PER_COUNT;
        let r = self.regs.adc;
        Ok(Measurement {
            currents: Abc::new(amps(r[0]), amps(r[1]), amps(r[2])),
            dc_voltage: f32::from(r[3]) * VOLTS_PER_COUNT,
            fault_input: self.regs.fault_pin,
        })
    }

    fn set_duties(&mut self, duties: Abc<f32>) -> Result<(), Infallible> {
        let ccr = |d: f32| (d.clamp(0.0, 1.0) * f32::from(ARR)).round() as u16;
        self.regs.ccr = [ccr(duties.a), ccr(duties.b), ccr(duties.c)];
        self.regs.moe = true;
        self.writes += 1;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), Infallible> {
        self.regs.moe = false;
        self.writes += 1;
        Ok(())
    }

    fn resync(&mut self) -> Result<(), Infallible> {
        // The timer restarts from the centre of its period: the next conversion is now.
        self.convert();
        Ok(())
    }
}

/// The pulse test: the timer forces one switch state for the pulse (one-pulse mode), the ADC converts at
/// its end, then the firmware's decay routine brings the current back (here the simulator's).
impl Probe<f32> for MockBoard {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: f32) -> Result<PhaseCurrents<f32>, SimProbeError> {
        let i = self.plant.pulse(vector, f64::from(duration))?;
        let count = |x: f64| (x as f32 / AMPS_PER_COUNT).round() * AMPS_PER_COUNT;
        Ok(PhaseCurrents::new(count(i.a), count(i.b), count(i.c)))
    }

    fn decay(&mut self, timeout: f32) -> Result<f32, SimProbeError> {
        self.plant.decay(f64::from(timeout)).map(|t| t as f32)
    }

    fn short(&mut self, duration: f32) -> Result<PhaseCurrents<f32>, SimProbeError> {
        let i = self.plant.short(f64::from(duration))?;
        let count = |x: f64| (x as f32 / AMPS_PER_COUNT).round() * AMPS_PER_COUNT;
        Ok(PhaseCurrents::new(count(i.a), count(i.b), count(i.c)))
    }
}

/// The electrical speed of `rpm` on the Table III motor (5 pole pairs).
pub(crate) fn rpm(rpm: f32) -> f32 {
    rpm * core::f32::consts::PI / 30.0 * 5.0
}
