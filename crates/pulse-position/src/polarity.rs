//! Long pulses: the magnet polarity, i.e. whether the d axis is at θ̂ or θ̂ + 180°.
//!
//! A long pulse drives the current far enough that the d-axis iron saturates when the pulse adds to the
//! magnet flux and does not when it opposes it, so the peak along `+d` exceeds the peak along `−d`. The peaks
//! of long pulses still carry the saliency term `cos(2θ − 2φ)` as well, and on a strongly salient machine it is
//! as large as the polarity term `cos(θ − φ)`. Two rules are offered:
//!
//! - [`PolarityRule::OppositePairs`] (default, robust): pulse each phase axis in both directions and take the
//!   differences `D_k = I(+φk) − I(−φk)`. The saliency term is even and cancels in each difference; the
//!   first-harmonic sum `(2/3)·Σ D_k·e^{jφk}` projected on the estimated d axis is `I(+d) − I(−d)`, whose sign
//!   is the polarity.
//! - [`PolarityRule::PaperTable2`] (the paper's Table 2): pulse (100), (010), (001); the phase with the
//!   largest peak locates the magnet north in the 120° sector centred on its axis, which picks the candidate
//!   nearer that axis. Saliency can move the largest peak to the wrong phase (see the docs for where).
//!
//! Each repeated set gives a signed margin (positive for θ̂, negative for θ̂ + 180°) and a vote; the result is
//! reported as ambiguous when the mean margin is below the configured threshold or the votes disagree with it.

use crate::{Scalar, SwitchVector, of};

/// Which long-pulse rule decides the polarity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum PolarityRule {
    /// Opposite vectors on all three phase axes, compared pairwise (saliency cancels).
    #[default]
    OppositePairs,
    /// The paper's Table 2: the phase with the largest of three positive-axis peaks.
    PaperTable2,
}

impl PolarityRule {
    /// The vectors of one long-pulse set, in the order they are applied (opposites back to back, so the
    /// torque impulses of a pair cancel).
    pub const fn vectors(self) -> &'static [SwitchVector] {
        use SwitchVector::*;
        match self {
            PolarityRule::OppositePairs => &[V100, V011, V010, V101, V001, V110],
            PolarityRule::PaperTable2 => &SwitchVector::PHASE_AXES,
        }
    }

    /// The signed margin of one set of long-pulse peaks (indexed by [`SwitchVector::index`], each the
    /// current along its vector), given θ modulo π. Positive favours θ̂, negative θ̂ + π.
    ///
    /// - `OppositePairs`: `(I(+d̂) − I(−d̂)) / Ī`, the polarity asymmetry along the estimated d axis relative
    ///   to the mean peak.
    /// - `PaperTable2`: `cos(θ̂ − φ_max)·(I_max − I_second)/Ī`: the separation of the winning peak, signed by
    ///   which candidate lies nearer the winning axis.
    ///
    /// ```
    /// use pulse_position::{PolarityRule, SwitchVector};
    /// // d axis at 200°: peaks larger along the magnet (first harmonic) plus saliency (second).
    /// let th = 200f64.to_radians();
    /// let peaks = SwitchVector::ALL.map(|v| {
    ///     let e = th - v.angle::<f64>();
    ///     10.0 + 1.5 * e.cos() + 2.0 * (2.0 * e).cos()
    /// });
    /// let m = PolarityRule::OppositePairs.margin(&peaks, 20f64.to_radians());
    /// assert!((m + 0.3).abs() < 1e-12); // −(2·1.5)/10: the north pole is at θ̂ + 180°
    /// ```
    pub fn margin<T: Scalar>(self, peaks: &[T; 6], angle_mod_pi: T) -> T {
        let (s, c) = angle_mod_pi.sin_cos();
        match self {
            PolarityRule::OppositePairs => {
                let d = [peaks[0] - peaks[3], peaks[2] - peaks[5], peaks[4] - peaks[1]];
                // Σ D_k e^{jφk}, φ = 0°, 120°, 240°.
                let x = d[0] - (d[1] + d[2]) * of(0.5);
                let y = (d[1] - d[2]) * of(crate::HALF_SQRT_3);
                let mean = peaks.iter().fold(T::zero(), |acc, &p| acc + p) / of(6.0);
                (x * c + y * s) * of(2.0 / 3.0) / mean
            }
            PolarityRule::PaperTable2 => {
                let p = [peaks[0], peaks[2], peaks[4]];
                let mut order = [0usize, 1, 2];
                order
                    .sort_unstable_by(|&i, &j| p[j].partial_cmp(&p[i]).unwrap_or(core::cmp::Ordering::Equal));
                let winner = crate::Phase::ALL[order[0]].axis::<T>();
                let mean = (p[0] + p[1] + p[2]) / of(3.0);
                (angle_mod_pi - winner).cos() * (p[order[0]] - p[order[1]]) / mean
            }
        }
    }
}

/// The polarity verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Polarity {
    /// The magnet north is at θ̂ (the modulo-180° estimate).
    AsEstimated,
    /// The magnet north is at θ̂ + 180°.
    Flipped,
    /// The long pulses did not decide with enough margin; no full angle is reported.
    Ambiguous,
}

/// The polarity decision with its evidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolarityDecision<T> {
    /// The verdict.
    pub polarity: Polarity,
    /// Mean signed margin over the repeated sets (see [`PolarityRule::margin`]).
    pub margin: T,
    /// Sets whose margin favoured θ̂.
    pub votes_as_estimated: u16,
    /// Sets whose margin favoured θ̂ + 180°.
    pub votes_flipped: u16,
    /// The rule used.
    pub rule: PolarityRule,
}

impl<T: Scalar> PolarityDecision<T> {
    /// Combines the per-set margins: majority vote, confirmed by the sign of the mean margin, and ambiguous
    /// when `|mean margin| < threshold`, when the vote ties or when vote and mean disagree.
    ///
    /// ```
    /// use pulse_position::{Polarity, PolarityDecision, PolarityRule};
    /// let d = PolarityDecision::from_margins(PolarityRule::OppositePairs, &[0.3, 0.25, -0.01], 0.05);
    /// assert_eq!(d.polarity, Polarity::AsEstimated);
    /// assert_eq!((d.votes_as_estimated, d.votes_flipped), (2, 1));
    /// let d = PolarityDecision::from_margins(PolarityRule::OppositePairs, &[0.02, 0.01], 0.05);
    /// assert_eq!(d.polarity, Polarity::Ambiguous);
    /// ```
    pub fn from_margins(rule: PolarityRule, margins: &[T], threshold: T) -> Self {
        let mut votes = Votes::new();
        margins.iter().for_each(|&m| votes.add(m));
        votes.decide(rule, threshold)
    }
}

/// Running tally of per-set margins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Votes<T> {
    sum: T,
    sets: u16,
    plus: u16,
    minus: u16,
}

impl<T: Scalar> Votes<T> {
    pub(crate) fn new() -> Self {
        Self { sum: T::zero(), sets: 0, plus: 0, minus: 0 }
    }

    pub(crate) fn add(&mut self, m: T) {
        self.sum = self.sum + m;
        self.sets = self.sets.saturating_add(1);
        if m > T::zero() {
            self.plus = self.plus.saturating_add(1);
        } else if m < T::zero() {
            self.minus = self.minus.saturating_add(1);
        }
    }

    pub(crate) fn decide(&self, rule: PolarityRule, threshold: T) -> PolarityDecision<T> {
        let (plus, minus) = (self.plus, self.minus);
        let margin = if self.sets == 0 { T::zero() } else { self.sum / of(f64::from(self.sets)) };
        let polarity = if margin.is_nan() || margin.abs() < threshold {
            Polarity::Ambiguous
        } else if plus > minus && margin > T::zero() {
            Polarity::AsEstimated
        } else if minus > plus && margin < T::zero() {
            Polarity::Flipped
        } else {
            Polarity::Ambiguous
        };
        PolarityDecision { polarity, margin, votes_as_estimated: plus, votes_flipped: minus, rule }
    }
}
