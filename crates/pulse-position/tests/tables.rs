//! The detection tables decided on the simulated motor: the paper's Table 1 and Table 2 as printed
//! (`tests/data/paper-tables.md`), and the table this crate ships.

mod common;

use common::{Model, MotorProbe};
use proptest::prelude::*;
use pulse_position::table::{Condition, SECTOR_TABLE, TableRow};
use pulse_position::{PeakSet, Phase, Probe, SaliencyFit, SwitchVector};

const PAPER_TABLES: &str = include_str!("data/paper-tables.md");

/// Short-pulse deltas `[ΔIa, ΔIb, ΔIc]` on the simulated motor: from the paper's three vectors on the
/// linear model; from all six (opposites averaged, as the detector does by default) on the saturating one,
/// where the three-vector deltas carry the magnet-bias term (up to 1.9° of angle, see the `model` tests).
fn deltas(model: Model, deg: f64) -> [f64; 3] {
    let mut probe = MotorProbe::locked(model, deg.to_radians());
    let mut peaks = PeakSet::new();
    let vectors: &[SwitchVector] =
        if model == Model::Linear { &SwitchVector::PHASE_AXES } else { &SwitchVector::ALL };
    for &v in vectors {
        peaks.add(v, v.along(probe.pulse(v, 30e-6).unwrap()));
        probe.decay(5e-3).unwrap();
    }
    SaliencyFit::from_axis_peaks(peaks.axis_peaks().unwrap()).deltas
}

/// Long-pulse (300 µs) peaks `[Ia, Ib, Ic]` of (100), (010), (001) on the saturating motor.
fn long_peaks(deg: f64) -> [f64; 3] {
    let mut probe = MotorProbe::locked(Model::Saturating, deg.to_radians());
    SwitchVector::PHASE_AXES.map(|v| {
        let i = v.along(probe.pulse(v, 300e-6).unwrap());
        probe.decay(5e-3).unwrap();
        i
    })
}

// ---- the paper's tables, parsed from the transcription -----------------------------------------------

fn phase(s: &str) -> Phase {
    match s.trim().chars().last() {
        Some('a') => Phase::A,
        Some('b') => Phase::B,
        Some('c') => Phase::C,
        _ => panic!("no phase in {s:?}"),
    }
}

fn condition(cell: &str) -> Condition {
    let (lhs, rhs, greater) = match (cell.split_once('>'), cell.split_once('<')) {
        (Some((l, r)), None) => (l, r, true),
        (None, Some((l, r))) => (l, r, false),
        _ => panic!("not a comparison: {cell:?}"),
    };
    match (rhs.trim(), greater) {
        ("0", true) => Condition::Positive(phase(lhs)),
        ("0", false) => Condition::Negative(phase(lhs)),
        (r, true) => Condition::Greater(phase(lhs), phase(r)),
        (r, false) => Condition::Greater(phase(r), phase(lhs)),
    }
}

/// The table rows under a heading: the cells of each `|`-row after the header and separator lines.
fn rows_after(heading: &str) -> Vec<Vec<String>> {
    let start = PAPER_TABLES.find(heading).expect("heading in the transcription");
    PAPER_TABLES[start..]
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

/// Table 1 as printed: its first sector (in [0, 180) after reduction) and its three conditions.
fn paper_table1() -> Vec<TableRow> {
    rows_after("## Table 1")
        .iter()
        .map(|cells| {
            let first = cells[0].split(" or ").next().unwrap();
            let (a, b) = first.split_once('-').unwrap();
            let (a, b): (u16, u16) = (a.trim().parse().unwrap(), b.trim().parse().unwrap());
            // "180-195 or 360-375" is the sector 0-15 modulo 180°.
            let (from_deg, to_deg) = (a % 180, (a % 180) + (b - a));
            TableRow { from_deg, to_deg, conditions: [1, 2, 3].map(|k| condition(&cells[k])) }
        })
        .collect()
}

/// Table 2 as printed: the pulsed phase and the sector (degrees, as a centre ± 60°) it claims.
fn paper_table2() -> Vec<(Phase, f64)> {
    rows_after("## Table 2")
        .iter()
        .map(|cells| {
            let winner = match cells[0].rsplit_once('(').unwrap().1.trim_end_matches(')') {
                "100" => Phase::A,
                "010" => Phase::B,
                "001" => Phase::C,
                v => panic!("vector {v}"),
            };
            // The claimed range: the two numbers of "lo° < θ < hi°" (the OCR minus sign is U+2212).
            let nums: Vec<f64> = cells[2]
                .replace('−', "-")
                .split(|c: char| !(c.is_ascii_digit() || c == '-'))
                .filter_map(|t| t.parse().ok())
                .collect();
            (winner, 0.5 * (nums[0] + nums[1]))
        })
        .collect()
}

#[test]
fn transcription_parses_as_printed() {
    let t1 = paper_table1();
    assert_eq!(t1.len(), 12);
    use Condition::*;
    assert_eq!((t1[0].from_deg, t1[0].to_deg), (15, 30));
    assert_eq!(t1[0].conditions, [Greater(Phase::A, Phase::C), Negative(Phase::B), Positive(Phase::A)]);
    assert_eq!((t1[11].from_deg, t1[11].conditions[0]), (0, Greater(Phase::C, Phase::B)));
    let t2 = paper_table2();
    assert_eq!(t2, vec![(Phase::A, 0.0), (Phase::B, 120.0), (Phase::C, 240.0)]);
}

/// 15° sector index (0..12) of an angle modulo 180°.
fn sector(deg: f64) -> usize {
    (deg.rem_euclid(180.0) / 15.0) as usize
}

/// Angles away from the 15° sector boundaries, where two deltas tie or one vanishes.
fn interior() -> impl Strategy<Value = f64> {
    (0u32..24, 0.02..0.98f64).prop_map(|(k, f)| 15.0 * (f64::from(k) + f))
}

/// What the tests found for the paper's Table 1: every row holds over its own sector (both halves), but
/// six rows also hold over two further sectors. Listed by row (printed order): the sectors (start, degrees
/// mod 180) where the row holds.
const TABLE1_HOLDS_ON: [&[u16]; 12] = [
    &[0, 15, 165], // "15-30": also 0-15 and 165-180
    &[30],
    &[45],
    &[60, 75, 90], // "60-75": also 75-90 and 90-105
    &[75],
    &[90, 105, 120], // "90-105"
    &[75, 90, 105],  // "105-120"
    &[120],
    &[135],
    &[0, 150, 165], // "150-165"
    &[165],
    &[0, 15, 30], // "180-195", i.e. 0-15
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// Each printed row of Table 1 holds over its whole sector (and the sector 180° on).
    #[test]
    fn paper_table1_rows_hold_on_their_sectors(row in 0usize..12, f in 0.02..0.98f64, half in 0..2u8) {
        let r = paper_table1()[row];
        let deg = f64::from(r.from_deg) + 15.0 * f + 180.0 * f64::from(half);
        prop_assert!(r.holds(deltas(Model::Linear, deg)), "row {row} fails at {deg}°");
    }

    /// Which printed rows hold at a given angle: exactly the ones listed in `TABLE1_HOLDS_ON`, so the
    /// rows overlap wherever a sector appears in more than one list.
    #[test]
    fn paper_table1_overlaps_are_as_found(deg in interior()) {
        let d = deltas(Model::Linear, deg);
        let s = (15 * sector(deg)) as u16;
        for (row, r) in paper_table1().iter().enumerate() {
            prop_assert_eq!(r.holds(d), TABLE1_HOLDS_ON[row].contains(&s), "row {} at {}°", row, deg);
        }
    }

    /// The shipped table: at every angle (off the boundaries) exactly one row holds, and it is the row of
    /// the angle's sector — unique and complete over [0°, 180°), on both magnetic models.
    #[test]
    fn shipped_table_is_unique_and_complete(deg in interior()) {
        for model in Model::ALL {
            let d = deltas(model, deg);
            let holding: Vec<_> = SECTOR_TABLE.iter().filter(|r| r.holds(d)).collect();
            prop_assert_eq!(holding.len(), 1, "{:?} at {}°", model, deg);
            prop_assert!(holding[0].contains_deg(deg), "{:?} at {}°: row {:?}", model, deg, holding[0]);
        }
    }
}

#[test]
fn shipped_table_tiles_the_half_turn() {
    for (k, r) in SECTOR_TABLE.iter().enumerate() {
        assert_eq!((r.from_deg, r.to_deg), (15 * k as u16, 15 * k as u16 + 15));
    }
}

/// Reading the printed table first-match-wins, as a controller would, gives the wrong sector in half of
/// the sectors.
#[test]
fn paper_table1_first_match_is_wrong_in_six_sectors() {
    let t1 = paper_table1();
    let wrong: Vec<u16> = (0..12u16)
        .map(|k| 15 * k)
        .filter(|&s| {
            let d = deltas(Model::Linear, f64::from(s) + 7.5);
            let first = t1.iter().find(|r| r.holds(d)).expect("some row holds");
            first.from_deg != s
        })
        .collect();
    println!("first-match Table 1 is wrong in sectors starting at {wrong:?}");
    assert_eq!(wrong, vec![0, 75, 90, 105, 120, 165]);
}

/// Table 2 on the saturating motor: where does the largest long-pulse peak put the magnet north?
/// Found: the pulsed phase with the largest peak is the phase whose axis is nearest the d axis *in either
/// direction* when the d axis is within ≈ 12° of the axis's opposite — saliency beats saturation there.
fn table2_winner(deg: f64) -> Phase {
    let p = long_peaks(deg);
    let k = (0..3).max_by(|&i, &j| p[i].total_cmp(&p[j])).unwrap();
    Phase::ALL[k]
}

/// Half-width (degrees) of the wrong zone that Table 2 has around each sector edge (60°, 180°, 300°).
fn table2_edge_zone() -> f64 {
    // Bisect the edge of the zone below 180°: for θ slightly below 180° the magnet north is in the (010)
    // sector, but phase a's peak wins.
    let (mut ok, mut bad) = (150.0, 180.0);
    assert_eq!(table2_winner(ok), Phase::B);
    assert_eq!(table2_winner(bad), Phase::A);
    for _ in 0..20 {
        let mid = 0.5 * (ok + bad);
        if table2_winner(mid) == Phase::B { ok = mid } else { bad = mid }
    }
    180.0 - 0.5 * (ok + bad)
}

#[test]
fn paper_table2_fails_near_its_sector_edges() {
    let zone = table2_edge_zone();
    println!("Table 2 is wrong within ±{zone:.2}° of 60°, 180° and 300°");
    assert!(zone > 8.0 && zone < 16.0, "zone {zone}");
    // Each row holds at its centre and within ±(60° − zone) of it; on the far side of each edge, the
    // opposite phase's row claims the angle: a wrong call, not a tie.
    for (winner, centre) in paper_table2() {
        for off in [-(60.0 - zone) + 0.5, 0.0, 60.0 - zone - 0.5] {
            assert_eq!(table2_winner(centre + off), winner, "centre {centre} offset {off}");
        }
        for edge in [centre - 60.0, centre + 60.0] {
            let inside = edge + if edge < centre { 0.5 } else { -0.5 };
            assert_ne!(table2_winner(inside), winner, "just inside {edge}° the row's own phase loses");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Table 2's rows as a property over their claimed sectors: they hold away from the edge zones and
    /// fail inside them.
    #[test]
    fn paper_table2_rows_over_their_sectors(row in 0usize..3, off in -59.5..59.5f64) {
        let (winner, centre) = paper_table2()[row];
        let zone = 12.0; // within the measured band of `paper_table2_fails_near_its_sector_edges`
        let holds = table2_winner(centre + off) == winner;
        if off.abs() < 60.0 - zone - 4.0 {
            prop_assert!(holds, "row {} fails at {}°", row, centre + off);
        } else if off.abs() > 60.0 - zone + 4.0 {
            prop_assert!(!holds, "row {} holds at {}° inside the edge zone", row, centre + off);
        }
    }
}
