//! Space-vector PWM for a two-level inverter with a centre-aligned carrier.
//!
//! **Modulation.** Min-max zero-sequence injection: the phase references from the inverse Clarke
//! transform are shifted by `−(max + min)/2` and mapped to duties `d = 1/2 + v/Vdc`. This gives the
//! same period-average voltages as classic seven-segment SVPWM (equal zero-vector dwell times) and
//! reaches the whole hexagon: the linear range is the inscribed circle `|v| ≤ Vdc/√3`, and any vector
//! with `max − min ≤ Vdc` (inside the hexagon with vertices at `2 Vdc / 3`) is produced exactly.
//!
//! **Over-modulation.** A command outside the hexagon is scaled radially onto it (the angle is kept,
//! the magnitude clipped). [`Modulation::scale`] reports the factor so that the current controller
//! can track what was really applied. The current controller normally limits its command to a circle
//! first (see `FocConfig::modulation_limit`), so this only acts when that limit is set above the
//! inscribed circle.
//!
//! **Switch timing.** Leg `k` is high for `d_k T` centred in the period, so (000) sits at the period
//! edges and (111) in the middle; [`Modulation::segments`] lists the seven resulting switch states and
//! their dwell fractions. States are named by their bits `C1 C2 C3` (bit 2 = C1 = phase a, 1 = upper
//! switch on): (100) lies on +a, (010) on +b, (001) on +c.

use crate::error::positive;
use pmsm_model::frames::{Abc, AlphaBeta};
use pmsm_model::{FieldError, Real};

/// `1/√3`: the linear range is `Vdc/√3` (a literal, because `f64::sqrt` is not available without std).
pub(crate) const FRAC_1_SQRT_3: f64 = 0.577_350_269_189_625_8;

/// The radius `m Vdc/√3` (V) of the voltage circle for the modulation limit `m` and the DC link `vdc`
/// (V): the limit of the dq PI, and what field weakening plans against.
#[inline]
pub(crate) fn voltage_circle<T: Real>(m: T, vdc: T) -> T {
    m * (vdc * T::of(FRAC_1_SQRT_3))
}

/// A space-vector modulator for one DC-link voltage.
///
/// ```
/// use foc_controller::Svpwm;
/// use pmsm_model::frames::AlphaBeta;
/// let m = Svpwm::new(316.0_f64).unwrap().modulate(AlphaBeta::new(100.0, 0.0));
/// assert!((m.duties.a - m.duties.b - 150.0 / 316.0).abs() < 1e-12); // v_ab = 1.5 · 100 V
/// assert_eq!(m.scale, 1.0); // inside the linear range
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Svpwm<T> {
    vdc: T,
    inv_vdc: T,
}

/// The result of modulating one voltage command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Modulation<T> {
    /// Upper-switch duty cycle of each leg, in `[0, 1]`.
    pub duties: Abc<T>,
    /// The αβ voltage these duties produce on average over a period (the command, scaled if it was
    /// outside the hexagon).
    pub v_ab: AlphaBeta<T>,
    /// Radial scale applied to the command: `1` in the linear and hexagon range, `< 1` when the
    /// command was outside the hexagon.
    pub scale: T,
}

/// One piece of a PWM period: a switch state held for a fraction of the period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment<T> {
    /// Switch state bits `C1 C2 C3` (bit 2 = C1 = phase a).
    pub bits: u8,
    /// Fraction of the PWM period spent in this state, in `[0, 1]`.
    pub fraction: T,
}

/// Turn-on and turn-off instants of one leg within a period, from the period start (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edges<T> {
    /// Instant the upper switch turns on.
    pub on: T,
    /// Instant the upper switch turns off.
    pub off: T,
}

impl<T: Real> Svpwm<T> {
    /// A modulator for DC-link voltage `vdc` (V, finite and > 0).
    pub fn new(vdc: T) -> Result<Self, FieldError> {
        positive("dc_voltage", vdc).map(Self::from_valid)
    }

    /// [`Svpwm::new`] for a voltage already known to be finite and > 0 (the current controller builds
    /// one per sample for the measured DC link).
    #[inline]
    pub(crate) fn from_valid(vdc: T) -> Self {
        Self { vdc, inv_vdc: T::one() / vdc }
    }

    /// DC-link voltage (V).
    pub fn dc_voltage(&self) -> T {
        self.vdc
    }

    /// Radius of the linear range, `Vdc / √3` (V): the largest voltage available at every angle.
    pub fn linear_limit(&self) -> T {
        self.vdc * T::of(FRAC_1_SQRT_3)
    }

    /// Duties for the αβ voltage command `v` (V). Non-finite commands give 50 % duties (zero voltage).
    #[inline]
    pub fn modulate(&self, v: AlphaBeta<T>) -> Modulation<T> {
        let half = T::of(0.5);
        if !(v.alpha.is_finite() && v.beta.is_finite()) {
            return Modulation {
                duties: Abc::new(half, half, half),
                v_ab: AlphaBeta::default(),
                scale: T::zero(),
            };
        }
        let p = v.to_abc();
        let max = p.a.max(p.b).max(p.c);
        let min = p.a.min(p.b).min(p.c);
        let span = max - min;
        let scale = if span > self.vdc { self.vdc / span } else { T::one() };
        let offset = (max + min) * half;
        let k = scale * self.inv_vdc;
        // Rounding can put a duty a few ulp outside [0, 1] exactly on the hexagon.
        let duty = |x: T| (half + (x - offset) * k).max(T::zero()).min(T::one());
        Modulation { duties: Abc::new(duty(p.a), duty(p.b), duty(p.c)), v_ab: v * scale, scale }
    }
}

impl<T: Real> Modulation<T> {
    /// Whether the command was outside the hexagon and had to be scaled.
    pub fn overmodulated(&self) -> bool {
        self.scale < T::one()
    }

    /// The seven switch states of a centre-aligned period, in time order, with their dwell fractions:
    /// (000), one leg high, two legs high, (111), and back. Fractions sum to 1; some may be zero.
    ///
    /// ```
    /// use foc_controller::Svpwm;
    /// use pmsm_model::frames::AlphaBeta;
    /// let m = Svpwm::new(300.0_f64).unwrap().modulate(AlphaBeta::new(80.0, 30.0));
    /// let s = m.segments();
    /// assert_eq!([s[0].bits, s[1].bits, s[2].bits, s[3].bits], [0b000, 0b100, 0b110, 0b111]);
    /// assert!((s.iter().map(|x| x.fraction).sum::<f64>() - 1.0).abs() < 1e-12);
    /// ```
    pub fn segments(&self) -> [Segment<T>; 7] {
        let d = self.duties.to_array();
        // Order the legs by decreasing duty: the leg with the longest on-time switches on first.
        let mut order = [0usize, 1, 2];
        if d[order[0]] < d[order[1]] {
            order.swap(0, 1);
        }
        if d[order[1]] < d[order[2]] {
            order.swap(1, 2);
        }
        if d[order[0]] < d[order[1]] {
            order.swap(0, 1);
        }
        let bit = |k: usize| 0b100u8 >> k;
        let (hi, mid, lo) = (d[order[0]], d[order[1]], d[order[2]]);
        let half = T::of(0.5);
        let one = bit(order[0]);
        let two = one | bit(order[1]);
        let zero_edge = Segment { bits: 0b000, fraction: (T::one() - hi) * half };
        let first = Segment { bits: one, fraction: (hi - mid) * half };
        let second = Segment { bits: two, fraction: (mid - lo) * half };
        [zero_edge, first, second, Segment { bits: 0b111, fraction: lo }, second, first, zero_edge]
    }

    /// Turn-on and turn-off instants of each leg within a period of length `period` (s):
    /// leg `k` is high during `[(1 − d_k) T/2, (1 + d_k) T/2)`.
    pub fn edges(&self, period: T) -> Abc<Edges<T>> {
        let half = T::of(0.5) * period;
        let e = |d: T| Edges { on: half - d * half, off: half + d * half };
        Abc::new(e(self.duties.a), e(self.duties.b), e(self.duties.c))
    }
}
