//! Two-level three-phase inverter feeding a star-connected motor with a floating neutral.
//!
//! A leg's state `Ck = 1` connects phase k to the positive DC rail. With the neutral floating, the
//! phase-to-neutral voltages are `vk = Vdc (Ck − (C1 + C2 + C3)/3)`; the voltage vectors are named by
//! their switch states `(C1 C2 C3)`: (100) lies on +a, (010) on +b, (001) on +c.
//!
//! The simulator drives the motor either with period-averaged voltages ([`PwmMode::Averaged`]) or with
//! the exact switching instants of a centre-aligned carrier ([`PwmMode::Switching`]), with optional
//! dead time; the edge timing lives in [`Carrier`].

use crate::Real;
use crate::frames::Abc;
use core::fmt;

/// The switch states `(C1 C2 C3)` of the three inverter legs (1 = upper switch on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SwitchState {
    bits: u8,
}

impl SwitchState {
    /// (100): the vector on +a (the paper's U1).
    pub const S100: Self = Self { bits: 0b100 };
    /// (110): on +60°, i.e. −c.
    pub const S110: Self = Self { bits: 0b110 };
    /// (010): on +b (+120°, the paper's U2).
    pub const S010: Self = Self { bits: 0b010 };
    /// (011): on −a.
    pub const S011: Self = Self { bits: 0b011 };
    /// (001): on +c (−120°, the paper's U3).
    pub const S001: Self = Self { bits: 0b001 };
    /// (101): on −b.
    pub const S101: Self = Self { bits: 0b101 };
    /// (000): zero vector, all lower switches on.
    pub const S000: Self = Self { bits: 0b000 };
    /// (111): zero vector, all upper switches on.
    pub const S111: Self = Self { bits: 0b111 };
    /// The six active vectors in order of increasing angle (0°, 60°, …, 300°).
    pub const ACTIVE: [Self; 6] = [Self::S100, Self::S110, Self::S010, Self::S011, Self::S001, Self::S101];

    /// Builds a state from the three leg states (C1 = phase a).
    pub const fn new(c1: bool, c2: bool, c3: bool) -> Self {
        Self { bits: ((c1 as u8) << 2) | ((c2 as u8) << 1) | (c3 as u8) }
    }

    /// Builds a state from bits `C1 C2 C3` (bit 2 = C1); higher bits are ignored.
    ///
    /// ```
    /// use pmsm_model::inverter::SwitchState;
    /// let s = SwitchState::from_bits(0b100);
    /// let v = s.phase_voltages(300.0_f64);
    /// assert!((v.a - 200.0).abs() < 1e-12 && (v.b + 100.0).abs() < 1e-12);
    /// ```
    pub const fn from_bits(bits: u8) -> Self {
        Self { bits: bits & 0b111 }
    }

    /// The bits `C1 C2 C3` (bit 2 = C1).
    pub const fn bits(self) -> u8 {
        self.bits
    }

    /// State of leg `k` (0 = a, 1 = b, 2 = c).
    pub const fn leg(self, k: usize) -> bool {
        (self.bits >> (2 - (k % 3))) & 1 == 1
    }

    /// The opposite vector (all legs inverted); zero vectors map to each other.
    pub const fn opposite(self) -> Self {
        Self { bits: !self.bits & 0b111 }
    }

    /// Whether this is a zero vector (000) or (111).
    pub const fn is_zero(self) -> bool {
        self.bits == 0 || self.bits == 0b111
    }

    /// Phase-to-neutral voltages for a star load with floating neutral.
    #[inline]
    pub fn phase_voltages<T: Real>(self, vdc: T) -> Abc<T> {
        let c = |k: usize| if self.leg(k) { T::one() } else { T::zero() };
        pole_to_phase(Abc::new(c(0), c(1), c(2)) * vdc)
    }
}

impl fmt::Display for SwitchState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}{}", self.leg(0) as u8, self.leg(1) as u8, self.leg(2) as u8)
    }
}

/// Phase-to-neutral voltages from pole voltages (leg outputs against the negative rail): the floating
/// neutral sits at their mean because the winding's zero-sequence impedance carries no current.
#[inline]
pub fn pole_to_phase<T: Real>(pole: Abc<T>) -> Abc<T> {
    let n = pole.zero_sequence();
    Abc::new(pole.a - n, pole.b - n, pole.c - n)
}

/// How the simulator turns duty cycles into voltages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PwmMode {
    /// Period-averaged phase voltages (continuous, fast).
    #[default]
    Averaged,
    /// Exact switching instants of the centre-aligned carrier.
    Switching,
}

/// Period-averaged phase voltages for duties in `[0, 1]`, including the mean dead-time error: during
/// the dead time the leg follows its diode, which shortens the on-time for positive phase current and
/// lengthens it for negative current by `td` per period.
#[inline]
pub fn averaged_phase_voltages<T: Real>(
    duties: Abc<T>,
    vdc: T,
    dead_time_fraction: T,
    currents: Abc<T>,
) -> Abc<T> {
    let eff = |d: T, i: T| clamp01(d - dead_time_fraction * sign(i));
    pole_to_phase(
        Abc::new(eff(duties.a, currents.a), eff(duties.b, currents.b), eff(duties.c, currents.c)) * vdc,
    )
}

fn sign<T: Real>(x: T) -> T {
    if x > T::zero() {
        T::one()
    } else if x < T::zero() {
        -T::one()
    } else {
        T::zero()
    }
}

fn clamp01<T: Real>(x: T) -> T {
    x.max(T::zero()).min(T::one())
}

/// A free-running centre-aligned PWM carrier: in each period `[kT, (k+1)T)` leg `j` is high during
/// `[kT + (1 − dj) T/2, kT + (1 + dj) T/2)`, so zero vector (000) sits at the period edges and (111) in
/// the middle. Dead time delays the turn-on edge for positive current and the turn-off edge for negative
/// current (the diode carries the current in between).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Carrier<T> {
    period: T,
    dead_time: T,
}

impl<T: Real> Carrier<T> {
    /// A carrier with period `period` (s) and dead time `dead_time` (s).
    pub fn new(period: T, dead_time: T) -> Self {
        Self { period, dead_time }
    }

    /// The high interval of a leg with duty `d` within the period starting at `start`, for a phase current
    /// of sign given by `current`.
    #[inline]
    pub fn high_interval(&self, start: T, d: T, current: T) -> (T, T) {
        let h = T::of(0.5) * self.period;
        let d = clamp01(d);
        let mut on = start + (T::one() - d) * h;
        let mut off = start + (T::one() + d) * h;
        if d > T::zero() {
            if current > T::zero() {
                on = (on + self.dead_time).min(off);
            } else if current < T::zero() {
                off = (off + self.dead_time).min(start + self.period);
            }
        }
        (on, off)
    }

    /// Splits `[t0, t1)` (inside one carrier period starting at `start`) into at most seven pieces of
    /// constant switch state; `out` receives `(end time, state)` pairs in order and the count is returned.
    pub fn segments(
        &self,
        start: T,
        t0: T,
        t1: T,
        duties: Abc<T>,
        currents: Abc<T>,
        out: &mut [(T, SwitchState); 7],
    ) -> usize {
        let iv = [
            self.high_interval(start, duties.a, currents.a),
            self.high_interval(start, duties.b, currents.b),
            self.high_interval(start, duties.c, currents.c),
        ];
        // Edge times inside (t0, t1), sorted; at most two per leg.
        let mut edges = [T::zero(); 6];
        let mut n = 0;
        for &(on, off) in &iv {
            for e in [on, off] {
                if e > t0 && e < t1 {
                    edges[n] = e;
                    n += 1;
                }
            }
        }
        edges[..n].sort_unstable_by(|x, y| x.partial_cmp(y).unwrap_or(core::cmp::Ordering::Equal));
        let state_at = |t: T| {
            let hi = |k: usize| t >= iv[k].0 && t < iv[k].1;
            SwitchState::new(hi(0), hi(1), hi(2))
        };
        let mut count = 0;
        let mut a = t0;
        for &e in edges[..n].iter().chain(core::iter::once(&t1)) {
            if e > a {
                out[count] = (e, state_at((a + e) * T::of(0.5)));
                count += 1;
                a = e;
            }
        }
        count
    }
}
