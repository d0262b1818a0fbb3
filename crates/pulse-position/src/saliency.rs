//! Short pulses: the angle modulo 180° and the inductances from the saliency of the winding.
//!
//! At standstill a linear salient machine has, in the stationary αβ frame, the inductance matrix
//! `L(θ) = Σ·I + Δ·[[cos 2θ, sin 2θ], [sin 2θ, −cos 2θ]]` with `Σ = (Ld + Lq)/2`, `Δ = (Ld − Lq)/2`. Every
//! function of it (its inverse, the resistive step response) has the same form, so a pulse of amplitude
//! `V = 2/3·Vdc` on a phase axis at angle `φ` leaves the current along that axis at
//!
//! `I(φ) = I0 + ΔI0·cos(2θ − 2φ)`, `I0 = V(g_d + g_q)/2`, `ΔI0 = V(g_d − g_q)/2`,
//!
//! with `g_x = (1 − exp(−R·T/L_x))/R` (`→ T/L_x` without resistance). This is exact for the linear machine,
//! not a small-pulse approximation. Because `Σ_k e^{j2φ_k} = 0` and `Σ_k cos(2θ − 2φ_k)·e^{j2φ_k} =
//! (3/2)·e^{j2θ}` over the three phase axes, the weighted sum `Σ_k I_k·e^{j2φ_k}` is `(3/2)·ΔI0·e^{j2θ}`:
//! its argument is `2θ` and its modulus gives `ΔI0`, while the mean of the peaks gives `I0`. With `Ld < Lq`
//! (`g_d > g_q`) the peak is largest when the d axis lies on the pulsed axis.
//!
//! Averaging opposite vectors before the fit cancels every odd harmonic of the response in θ (the magnet
//! bias of a saturating d axis makes the +d and −d responses differ), which the three-vector fit would
//! otherwise alias onto `2θ`.

use crate::{Phase, Scalar, of, table};

/// Peak currents of one pulse duration, averaged per vector over the repeated pulses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakSet<T> {
    sum: [T; 6],
    count: [u16; 6],
}

impl<T: Scalar> Default for PeakSet<T> {
    fn default() -> Self {
        Self { sum: [T::zero(); 6], count: [0; 6] }
    }
}

impl<T: Scalar> PeakSet<T> {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one peak (the current along the vector, see [`crate::SwitchVector::along`]).
    pub fn add(&mut self, vector: crate::SwitchVector, peak: T) {
        let k = vector.index();
        self.sum[k] = self.sum[k] + peak;
        self.count[k] = self.count[k].saturating_add(1);
    }

    /// The mean peak of `vector`, if it was pulsed.
    pub fn mean(&self, vector: crate::SwitchVector) -> Option<T> {
        let k = vector.index();
        (self.count[k] > 0).then(|| self.sum[k] / of(f64::from(self.count[k])))
    }

    /// Peak per phase axis `[a, b, c]`: the positive vectors' peaks, averaged with their opposites' when
    /// those were pulsed too. `None` if a positive vector is missing.
    pub fn axis_peaks(&self) -> Option<[T; 3]> {
        let mut p = [T::zero(); 3];
        for (slot, v) in p.iter_mut().zip(crate::SwitchVector::PHASE_AXES) {
            let plus = self.mean(v)?;
            *slot = match self.mean(v.opposite()) {
                Some(minus) => (plus + minus) * of(0.5),
                None => plus,
            };
        }
        Some(p)
    }
}

/// The closed-form fit of the three phase-axis peaks `I_k = I0 + ΔI0·cos(2θ − 2φ_k)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaliencyFit<T> {
    /// `I0`: the mean peak (A).
    pub mean: T,
    /// `ΔI0`: the amplitude of the modulation of the peaks with 2θ (A).
    pub modulation: T,
    /// θ modulo π, in [0, π): the d axis up to its polarity.
    pub angle_mod_pi: T,
    /// `[ΔIa, ΔIb, ΔIc]`: each axis peak minus `I0` (the inputs of the detection table).
    pub deltas: [T; 3],
}

impl<T: Scalar> SaliencyFit<T> {
    /// Fits the phase-axis peaks `[Ia, Ib, Ic]`.
    ///
    /// ```
    /// use pulse_position::SaliencyFit;
    /// // Peaks of a machine whose d axis is at 100°: I0 = 1 A, ΔI0 = 0.2 A.
    /// let th = 100f64.to_radians();
    /// let p = [0.0, 120.0, 240.0].map(|a: f64| 1.0 + 0.2 * (2.0 * (th - a.to_radians())).cos());
    /// let fit = SaliencyFit::from_axis_peaks(p);
    /// assert!((fit.angle_mod_pi - th).abs() < 1e-12);
    /// assert!((fit.modulation - 0.2).abs() < 1e-12 && (fit.mean - 1.0).abs() < 1e-12);
    /// ```
    pub fn from_axis_peaks(p: [T; 3]) -> Self {
        let [a, b, c] = p;
        let half = of::<T>(0.5);
        // Σ_k I_k e^{j2φ_k} with 2φ = 0°, 240°, 480° ≡ 120° for a, b, c.
        let x = a - (b + c) * half;
        let y = (c - b) * of(crate::HALF_SQRT_3);
        let mean = (a + b + c) / of(3.0);
        let mut angle = y.atan2(x) * half;
        if angle < T::zero() {
            angle = angle + T::PI();
        }
        if angle >= T::PI() {
            angle = angle - T::PI();
        }
        Self {
            mean,
            modulation: x.hypot(y) * of(2.0 / 3.0),
            angle_mod_pi: angle,
            deltas: [a - mean, b - mean, c - mean],
        }
    }

    /// `ΔI0 / I0`: the relative depth of the saliency modulation (`(Lq − Ld)/(Lq + Ld)` for short pulses).
    pub fn saliency_ratio(&self) -> T {
        self.modulation / self.mean
    }

    /// θ modulo π from the detection table instead of the closed form: the centre of the 15° sector of the
    /// row of [`table::SECTOR_TABLE`] that the deltas satisfy.
    pub fn table_angle(&self) -> T {
        table::lookup(self.deltas).centre()
    }

    /// The ΔI of one phase.
    pub fn delta(&self, phase: Phase) -> T {
        self.deltas[phase.index()]
    }

    /// Identifies `Ld` and `Lq` from this fit of pulses of `pulse` seconds at DC-link voltage `dc_voltage`,
    /// correcting for the resistive drop of the stator resistance `resistance` (0 to ignore it).
    ///
    /// Inverts `I0 ± ΔI0 = V·g_{d,q}` with `g = (1 − exp(−R·T/L))/R`, exact for the linear machine.
    ///
    /// ```
    /// use pulse_position::SaliencyFit;
    /// let (ld, lq, r, t, vdc) = (5.47e-3, 7.58e-3, 1.4, 30e-6, 316.0);
    /// let g = |l: f64| (1.0 - (-r * t / l).exp()) / r;
    /// let v = 2.0 / 3.0 * vdc;
    /// let fit = SaliencyFit {
    ///     mean: v * (g(ld) + g(lq)) / 2.0,
    ///     modulation: v * (g(ld) - g(lq)) / 2.0,
    ///     angle_mod_pi: 0.0,
    ///     deltas: [0.0; 3],
    /// };
    /// let l = fit.inductances(t, vdc, r).unwrap();
    /// assert!((l.ld - ld).abs() < 1e-12 && (l.lq - lq).abs() < 1e-12);
    /// ```
    pub fn inductances(
        &self,
        pulse: T,
        dc_voltage: T,
        resistance: T,
    ) -> Result<Inductances<T>, IdentifyError> {
        positive_input("pulse", pulse)?;
        positive_input("dc_voltage", dc_voltage)?;
        if resistance < T::zero() || !resistance.is_finite() {
            return Err(IdentifyError::Input { field: "resistance", value: to_f64(resistance) });
        }
        let v = dc_voltage * of(2.0 / 3.0);
        let solve = |axis: char, peak: T| -> Result<T, IdentifyError> {
            let g = peak / v;
            let rg = resistance * g;
            if !g.is_finite() || g <= T::zero() || rg >= T::one() {
                return Err(IdentifyError::Unphysical { axis, admittance: to_f64(g) });
            }
            Ok(if resistance > T::zero() { -(resistance * pulse) / (T::one() - rg).ln() } else { pulse / g })
        };
        Ok(Inductances {
            ld: solve('d', self.mean + self.modulation)?,
            lq: solve('q', self.mean - self.modulation)?,
        })
    }
}

/// Identified d- and q-axis inductances (H).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inductances<T> {
    /// d-axis inductance (the smaller one for a machine with `Ld < Lq`).
    pub ld: T,
    /// q-axis inductance.
    pub lq: T,
}

/// Why the inductances could not be identified.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IdentifyError {
    /// An input is out of its range.
    Input {
        /// Name of the input.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The peaks imply a non-positive admittance `g = I/V` (or one at or beyond the resistive limit
    /// `1/R`) on an axis: they do not come from a passive winding pulsed at that voltage.
    Unphysical {
        /// `'d'` or `'q'`.
        axis: char,
        /// The admittance-time product `g` (s/H, i.e. A/V).
        admittance: f64,
    },
}

impl core::fmt::Display for IdentifyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            IdentifyError::Input { field, value } => {
                write!(f, "{field} = {value} must be positive and finite")
            }
            IdentifyError::Unphysical { axis, admittance } => {
                write!(f, "{axis}-axis pulse admittance {admittance} A/V is not that of a passive winding")
            }
        }
    }
}

impl core::error::Error for IdentifyError {}

fn positive_input<T: Scalar>(field: &'static str, x: T) -> Result<(), IdentifyError> {
    if x > T::zero() && x.is_finite() {
        Ok(())
    } else {
        Err(IdentifyError::Input { field, value: to_f64(x) })
    }
}

pub(crate) fn to_f64<T: Scalar>(x: T) -> f64 {
    x.to_f64().unwrap_or(f64::NAN)
}
