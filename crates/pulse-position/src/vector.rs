//! The six active voltage vectors of a two-level inverter, named by their switch states, and the phase
//! currents read back after a pulse.
//!
//! A switch state (C1 C2 C3) has bit C1 for phase a, C2 for b, C3 for c (1 = upper switch on). With a
//! star-connected winding and a floating neutral, (100) puts `2/3·Vdc` on the +a axis, (010) on +b, (001)
//! on +c, and (011), (101), (110) on −a, −b, −c. Every active vector therefore lies on one phase axis, with a
//! sign: the current that vector drives "along itself" is that signed phase current.

use crate::Scalar;
use core::fmt;

/// One stator phase; its magnetic axis is at 0° (a), +120° (b) or −120° (c) electrical.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// Phase a, axis at 0°.
    A,
    /// Phase b, axis at +120°.
    B,
    /// Phase c, axis at −120° (= 240°).
    C,
}

impl Phase {
    /// The three phases in order a, b, c.
    pub const ALL: [Phase; 3] = [Phase::A, Phase::B, Phase::C];

    /// Index 0, 1, 2 for a, b, c.
    pub const fn index(self) -> usize {
        match self {
            Phase::A => 0,
            Phase::B => 1,
            Phase::C => 2,
        }
    }

    /// Electrical angle of the phase axis in radians, in [0, 2π): 0, 2π/3, 4π/3.
    ///
    /// ```
    /// use pulse_position::Phase;
    /// assert!((Phase::B.axis::<f64>() - 2.0 * core::f64::consts::PI / 3.0).abs() < 1e-15);
    /// ```
    pub fn axis<T: Scalar>(self) -> T {
        T::FRAC_PI_3() * crate::of(2.0 * self.index() as f64)
    }
}

/// An active voltage vector, named by its switch states (C1 C2 C3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SwitchVector {
    /// (100): on +a, 0°.
    V100,
    /// (110): on −c, 60°.
    V110,
    /// (010): on +b, 120°.
    V010,
    /// (011): on −a, 180°.
    V011,
    /// (001): on +c, 240°.
    V001,
    /// (101): on −b, 300°.
    V101,
}

impl SwitchVector {
    /// All six vectors, ordered by angle (0°, 60°, …, 300°).
    pub const ALL: [SwitchVector; 6] = [
        SwitchVector::V100,
        SwitchVector::V110,
        SwitchVector::V010,
        SwitchVector::V011,
        SwitchVector::V001,
        SwitchVector::V101,
    ];

    /// The three vectors on the positive phase axes: (100), (010), (001) — the paper's U1, U2, U3.
    pub const PHASE_AXES: [SwitchVector; 3] = [SwitchVector::V100, SwitchVector::V010, SwitchVector::V001];

    /// The vector from its switch bits, `0bC1C2C3` (bit 2 = C1 = phase a); `None` for the zero vectors
    /// (000) and (111).
    ///
    /// ```
    /// use pulse_position::SwitchVector;
    /// assert_eq!(SwitchVector::from_bits(0b100), Some(SwitchVector::V100));
    /// assert_eq!(SwitchVector::from_bits(0b111), None);
    /// ```
    pub const fn from_bits(bits: u8) -> Option<Self> {
        match bits {
            0b100 => Some(SwitchVector::V100),
            0b110 => Some(SwitchVector::V110),
            0b010 => Some(SwitchVector::V010),
            0b011 => Some(SwitchVector::V011),
            0b001 => Some(SwitchVector::V001),
            0b101 => Some(SwitchVector::V101),
            _ => None,
        }
    }

    /// The switch bits `0bC1C2C3`.
    pub const fn bits(self) -> u8 {
        match self {
            SwitchVector::V100 => 0b100,
            SwitchVector::V110 => 0b110,
            SwitchVector::V010 => 0b010,
            SwitchVector::V011 => 0b011,
            SwitchVector::V001 => 0b001,
            SwitchVector::V101 => 0b101,
        }
    }

    /// Upper-switch states `[C1, C2, C3]` (phase a, b, c).
    pub const fn switches(self) -> [bool; 3] {
        let b = self.bits();
        [b & 0b100 != 0, b & 0b010 != 0, b & 0b001 != 0]
    }

    /// Position `k` in [`SwitchVector::ALL`]: the vector lies at `k·60°`.
    pub const fn index(self) -> usize {
        match self {
            SwitchVector::V100 => 0,
            SwitchVector::V110 => 1,
            SwitchVector::V010 => 2,
            SwitchVector::V011 => 3,
            SwitchVector::V001 => 4,
            SwitchVector::V101 => 5,
        }
    }

    /// Electrical angle of the vector in radians, in [0, 2π).
    pub fn angle<T: Scalar>(self) -> T {
        T::FRAC_PI_3() * crate::of(self.index() as f64)
    }

    /// The vector pointing the other way (all switches complemented).
    ///
    /// ```
    /// use pulse_position::SwitchVector;
    /// assert_eq!(SwitchVector::V100.opposite(), SwitchVector::V011);
    /// assert_eq!(SwitchVector::V110.opposite(), SwitchVector::V001);
    /// ```
    pub const fn opposite(self) -> Self {
        Self::ALL[(self.index() + 3) % 6]
    }

    /// The phase on whose axis the vector lies.
    pub const fn phase(self) -> Phase {
        match self {
            SwitchVector::V100 | SwitchVector::V011 => Phase::A,
            SwitchVector::V010 | SwitchVector::V101 => Phase::B,
            SwitchVector::V001 | SwitchVector::V110 => Phase::C,
        }
    }

    /// `true` when the vector points along its phase axis, `false` when against it.
    pub const fn is_positive(self) -> bool {
        matches!(self, SwitchVector::V100 | SwitchVector::V010 | SwitchVector::V001)
    }

    /// The current the vector drives along itself: its phase current, negated for the negative vectors.
    ///
    /// ```
    /// use pulse_position::{PhaseCurrents, SwitchVector};
    /// let i = PhaseCurrents::new(-1.0, 0.4, 0.6);
    /// assert_eq!(SwitchVector::V011.along(i), 1.0);
    /// assert_eq!(SwitchVector::V001.along(i), 0.6);
    /// ```
    pub fn along<T: Scalar>(self, i: PhaseCurrents<T>) -> T {
        let x = i.phase(self.phase());
        if self.is_positive() { x } else { -x }
    }
}

impl fmt::Display for SwitchVector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [a, b, c] = self.switches();
        write!(f, "{}{}{}", u8::from(a), u8::from(b), u8::from(c))
    }
}

/// Phase currents (A) read back at the end of a pulse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseCurrents<T> {
    /// Phase a current.
    pub a: T,
    /// Phase b current.
    pub b: T,
    /// Phase c current.
    pub c: T,
}

impl<T: Scalar> PhaseCurrents<T> {
    /// Builds a phase triple.
    pub const fn new(a: T, b: T, c: T) -> Self {
        Self { a, b, c }
    }

    /// The current of one phase.
    pub fn phase(self, p: Phase) -> T {
        match p {
            Phase::A => self.a,
            Phase::B => self.b,
            Phase::C => self.c,
        }
    }

    /// `true` when all three currents are finite.
    pub fn is_finite(self) -> bool {
        self.a.is_finite() && self.b.is_finite() && self.c.is_finite()
    }

    /// The largest absolute phase current.
    pub fn max_abs(self) -> T {
        self.a.abs().max(self.b.abs()).max(self.c.abs())
    }
}
