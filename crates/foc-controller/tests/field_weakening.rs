//! Field weakening and MTPV on the Table III motor: the reference against closed forms and a
//! brute-force search of the current disc, and the closed loop on the simulator with the true angle
//! (sensored) at `Ts` = 100 µs and a 10 kHz carrier, retuned with `FocConfig::tuned` (`ωc Ts = 0.5`
//! as in the preset): 8000 rpm at rated power, 0 → 8000 → 0 rpm at constant power, the DC-link step
//! 316 → 250 V at 4000 rpm under rated torque, a model error, the hysteresis current controller; and
//! with field weakening off, the outputs of the controller before it existed, to the bit.
//!
//! The model the checks use is the brief's steady state, written out here independently of the crate:
//! `vd = Rs id − ω Lq iq`, `vq = Rs iq + ω (Ld id + ψf)`, `Te = 1.5 np (ψf iq + (Ld − Lq) id iq)`.

use foc_controller::{
    CurrentStrategy, FieldWeakening, FieldWeakeningReference, FocConfig, FocController, FocInput, FocOutput,
    HysteresisConfig, HysteresisController, Machine, OperatingRegion, Tuning,
};
use pmsm_model::frames::Dq;
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::Linear;
use pmsm_model::mechanics::Load;
use pmsm_model::params::{InverterParams, MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sim::{RotorMode, Simulator};

const NP: f64 = 5.0;
const IM: f64 = 15.0;
const VDC: f64 = 316.0;
/// The voltage circle `Vdc/√3` at 316 V.
const CIRCLE: f64 = VDC * 0.577_350_269_189_625_8;
const TS: f64 = 100e-6;
/// Rated power: 3.3 N m at 4000 rpm.
const RATED_POWER: f64 = 3.3 * 4000.0 / 60.0 * core::f64::consts::TAU;

fn rpm(n: f64) -> f64 {
    n / 60.0 * core::f64::consts::TAU * NP
}

fn to_rpm(omega: f64) -> f64 {
    omega * 60.0 / (core::f64::consts::TAU * NP)
}

/// The motor's constants for the closed forms: (Rs, Ld, Lq, ψf).
fn constants(m: &Machine<f64>) -> (f64, f64, f64, f64) {
    (m.rs, m.ld, m.lq, m.psi_f)
}

fn table_iii() -> Machine<f64> {
    Machine::from_params(&MotorParams::chbeb2009())
}

fn voltage(m: &Machine<f64>, id: f64, iq: f64, w: f64) -> f64 {
    let (r, ld, lq, psi) = constants(m);
    (r * id - w * lq * iq).hypot(r * iq + w * (ld * id + psi))
}

fn torque(m: &Machine<f64>, id: f64, iq: f64) -> f64 {
    let (_, ld, lq, psi) = constants(m);
    1.5 * m.pole_pairs * (psi * iq + (ld - lq) * id * iq)
}

/// Best of `f` over the feasible points of a grid of `n` × `n` around `(id, iq)` ± `half` within the
/// disc; `None` if no point is feasible. `f` returns `None` for infeasible points.
fn best_on_grid(
    centre: (f64, f64),
    half: f64,
    n: usize,
    im: f64,
    f: &impl Fn(f64, f64) -> Option<f64>,
) -> Option<(f64, f64, f64)> {
    let mut best: Option<(f64, f64, f64)> = None;
    for a in 0..=n {
        let id = centre.0 - half + 2.0 * half * a as f64 / n as f64;
        for b in 0..=n {
            let iq = centre.1 - half + 2.0 * half * b as f64 / n as f64;
            if id * id + iq * iq > im * im {
                continue;
            }
            if let Some(v) = f(id, iq)
                && best.is_none_or(|(x, _, _)| v > x)
            {
                best = Some((v, id, iq));
            }
        }
    }
    best
}

/// Brute force: the largest value of `f` on the disc `|i| ≤ im`, by a 0.05 A grid over the disc and
/// finer grids around the best point so far, each ten times finer (to 5e-6 A). The first window is
/// ±0.5 A: along the voltage limit the torque is so flat that the coarse grid's best point may lie
/// tenths of an ampere from the optimum.
fn brute_force(im: f64, f: impl Fn(f64, f64) -> Option<f64>) -> Option<(f64, f64, f64)> {
    let mut best = best_on_grid((0.0, 0.0), im, (2.0 * im / 0.05) as usize, im, &f)?;
    for half in [0.5, 0.05, 0.005, 0.0005] {
        best = best_on_grid((best.1, best.2), half, 200, im, &f).unwrap_or(best);
    }
    Some(best)
}

/// The largest torque of sign `sign` with `|i| ≤ im` and `|v| ≤ v` at `w`, by brute force:
/// (torque, id, iq).
fn brute_max_torque(m: &Machine<f64>, w: f64, v: f64, im: f64, sign: f64) -> Option<(f64, f64, f64)> {
    brute_force(im, |id, iq| (voltage(m, id, iq, w) <= v).then(|| sign * torque(m, id, iq)))
        .map(|(t, id, iq)| (sign * t, id, iq))
}

/// The least current with the torque `t` and `|v| ≤ v` at `w`, by brute force along the curve of that
/// torque, `iq = t / (1.5 np (ψf + (Ld − Lq) id))`, sampled every 1e-5 A of `id` over the disc:
/// (|i|, id, iq).
fn brute_least_current(m: &Machine<f64>, w: f64, v: f64, im: f64, t: f64) -> Option<(f64, f64, f64)> {
    let (_, ld, lq, psi) = constants(m);
    let n = (2.0 * im / 1e-5) as usize;
    (0..=n)
        .map(|k| {
            let id = -im + 2.0 * im * k as f64 / n as f64;
            (id, t / (1.5 * m.pole_pairs * (psi + (ld - lq) * id)))
        })
        .filter(|&(id, iq)| id.hypot(iq) <= im && voltage(m, id, iq, w) <= v)
        .map(|(id, iq)| (id.hypot(iq), id, iq))
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// With `Rs` → 0 the voltage region is the ellipse `(Ld id + ψf)² + (Lq iq)² ≤ ψ²`, `ψ = V/ω`, and every
/// corner of the torque–speed envelope has a closed form; the reference must land on each to solver
/// precision (1e-6 A: the residual `Rs` of 1e-9 Ω moves them by `Rs |i| / (ω L)` ≈ 1e-10 A).
#[test]
fn the_reference_meets_the_closed_forms_of_the_lossless_ellipse() {
    let mut m = table_iii();
    m.rs = 1e-9;
    let (_, ld, lq, psi) = constants(&m);
    let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
    let v = CIRCLE;
    // Base speed: MTPA at Im just fits. id = −5.583 A, iq = 13.922 A; ω_b = V / |ψ(MTPA(Im))|.
    let a = fw.base().dq(IM);
    let w_base = v / (ld * a.d + psi).hypot(lq * a.q);
    println!("base speed at {v:.1} V: {:.0} rpm", to_rpm(w_base));
    assert_eq!(fw.point(IM, 0.999 * w_base, v, IM).unwrap().region, OperatingRegion::Base);
    let p = fw.point(IM, 1.001 * w_base, v, IM).unwrap();
    assert!(p.region == OperatingRegion::FieldWeakening && p.torque_limited);

    // MTPV: with ψd = ψ cos θ, ψq = ψ sin θ the torque is ∝ sin θ (κ ψ cos θ + ψf/Ld), κ = 1/Lq − 1/Ld;
    // dT/dθ = 0 gives ψd = (−ψf/Ld + √(ψf²/Ld² + 8 κ² ψ²)) / (4 κ).
    let kappa = 1.0 / lq - 1.0 / ld;
    let mtpv = |w: f64| {
        let flux = v / w;
        let psi_d =
            (-psi / ld + (psi * psi / (ld * ld) + 8.0 * kappa * kappa * flux * flux).sqrt()) / (4.0 * kappa);
        Dq::new((psi_d - psi) / ld, (flux * flux - psi_d * psi_d).sqrt() / lq)
    };
    // Where the MTPV current reaches Im (bisection on the closed form): above it MTPV, below it the
    // circle.
    let (mut lo, mut hi) = (w_base, 10.0 * w_base);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if mtpv(mid).norm() > IM { lo = mid } else { hi = mid }
    }
    let w_mtpv = 0.5 * (lo + hi);
    println!("MTPV from {:.0} rpm (|i| = {:.3} A)", to_rpm(w_mtpv), mtpv(w_mtpv).norm());
    for n in [7000.0, 8000.0, 12000.0, 20000.0] {
        let w = rpm(n);
        assert!(w > w_mtpv);
        let p = fw.point(IM, w, v, IM).unwrap();
        let c = mtpv(w);
        assert_eq!(p.region, OperatingRegion::Mtpv, "{n} rpm");
        assert!((p.i_dq - c).norm() < 1e-6, "{n} rpm: {:?} vs closed form {c:?}", p.i_dq);
    }

    // The circle between base speed and MTPV: (Ld id + ψf)² + Lq² (Im² − id²) = ψ², a quadratic in id.
    for k in 1..10 {
        let w = w_base + (w_mtpv - w_base) * f64::from(k) / 10.0;
        let flux = v / w;
        let (qa, qb, qc) = (ld * ld - lq * lq, 2.0 * ld * psi, psi * psi + lq * lq * IM * IM - flux * flux);
        // qa < 0: the root with + is the one within the disc (the other is beyond +Im).
        let id = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        let c = Dq::new(id, (IM * IM - id * id).sqrt());
        let p = fw.point(IM, w, v, IM).unwrap();
        assert_eq!(p.region, OperatingRegion::FieldWeakening);
        assert!((p.i_dq - c).norm() < 1e-6, "{:.0} rpm: {:?} vs closed form {c:?}", to_rpm(w), p.i_dq);
    }

    // Partial torque above base speed: the point is on the ellipse, id = (−ψf + √(ψ² − (Lq iq)²)) / Ld,
    // with the torque MTPA gives for the amplitude.
    for (n, is) in [(5000.0, 10.0), (6000.0, 6.0), (8000.0, 2.0), (8000.0, 6.0), (12000.0, 3.0)] {
        let w = rpm(n);
        let p = fw.point(is, w, v, IM).unwrap();
        assert_eq!((p.region, p.torque_limited), (OperatingRegion::FieldWeakening, false), "{n} rpm, {is} A");
        let flux = v / w;
        let id = (-psi + (flux * flux - (lq * p.i_dq.q).powi(2)).sqrt()) / ld;
        assert!((p.i_dq.d - id).abs() < 1e-6, "{n} rpm, {is} A: id {} vs {id}", p.i_dq.d);
        assert!((p.torque - fw.torque(fw.base().dq(is))).abs() < 1e-9);
    }
}

/// The largest torque the reference gives (the amplitude at ±Im) against a brute-force search of the
/// disc with `Rs`, over 0–12000 rpm, three voltages, motoring and braking: never less than the
/// search (which can only under-estimate, being a grid of feasible points) by more than its
/// resolution, and the point is feasible (so never more than the true maximum): MTPV is never chosen
/// where the circle gives more torque, nor the circle where MTPV does. (Where the search's best point
/// lies is no test: near the onset of MTPV the torque along the voltage limit is flat over tenths of
/// an ampere.)
#[test]
fn the_largest_torque_is_that_of_a_brute_force_search() {
    let m = table_iii();
    let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
    let (mut worst, mut regions) = (0.0_f64, [0usize; 3]);
    let mut mtpv_from = [f64::INFINITY; 3];
    for (k, v) in [CIRCLE, 250.0 / 3f64.sqrt(), 100.0].into_iter().enumerate() {
        for step in 0..=48 {
            let n = 250.0 * f64::from(step);
            let w = rpm(n);
            for sign in [1.0, -1.0] {
                let p = fw.point(sign * IM, w, v, IM).unwrap();
                let (t, _, _) = brute_max_torque(&m, w, v, IM, sign).unwrap();
                assert!(
                    voltage(&m, p.i_dq.d, p.i_dq.q, w) <= v * (1.0 + 1e-9)
                        && p.i_dq.norm() <= IM * (1.0 + 1e-9)
                );
                assert!((torque(&m, p.i_dq.d, p.i_dq.q) - p.torque).abs() < 1e-9);
                assert!(
                    sign * (p.torque - t) > -1e-4,
                    "{n} rpm, {v:.0} V, sign {sign}: {} vs brute force {t}",
                    p.torque
                );
                worst = worst.max((p.torque - t).abs());
                match p.region {
                    OperatingRegion::Base | OperatingRegion::FieldWeakening => {
                        regions[usize::from(p.region == OperatingRegion::FieldWeakening)] += 1;
                        assert!((p.i_dq.norm() - IM).abs() < 1e-9);
                    }
                    OperatingRegion::Mtpv => {
                        regions[2] += 1;
                        if sign > 0.0 {
                            mtpv_from[k] = mtpv_from[k].min(n);
                        }
                        assert!(p.i_dq.norm() < IM);
                    }
                    r => panic!("{n} rpm: {r:?}"),
                }
            }
        }
    }
    // Where MTPV begins at 182.4 V, motoring: with Rs it comes before the lossless 6561 rpm, because
    // the resistive drop shrinks the voltage left for the flux.
    let (mut lo, mut hi) = (rpm(3000.0), rpm(8000.0));
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fw.point(IM, mid, CIRCLE, IM).unwrap().region == OperatingRegion::Mtpv {
            hi = mid
        } else {
            lo = mid
        }
    }
    println!(
        "largest |Δ| against brute force {worst:.2e} N m; base {}, circle {}, MTPV {}; motoring MTPV \
         from {:?} rpm at 182.4/144.3/100 V (grid of 250 rpm), at 182.4 V from {:.0} rpm",
        regions[0],
        regions[1],
        regions[2],
        mtpv_from,
        to_rpm(hi)
    );
    assert!(worst < 1e-4);
}

/// Above base speed and below the torque limit, the reference is the least current that gives the
/// requested torque within the voltage, as the brute-force search finds it (to its resolution), in
/// all four quadrants; negative speed mirrors positive speed exactly.
#[test]
fn the_weakened_current_is_the_least_for_its_torque() {
    let m = table_iii();
    let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
    let (v, mut cases, mut worst) = (CIRCLE, 0, 0.0_f64);
    for n in [4500.0, 6000.0, 8000.0, 12000.0] {
        for is in [-10.0, -4.0, -1.0, -0.2, 0.0, 0.2, 1.0, 4.0, 10.0] {
            let w = rpm(n);
            let p = fw.point(is, w, v, IM).unwrap();
            // Exact but for zero torque, whose sign (motoring or braking) the mirror swaps.
            let mirrored = fw.point(-is, -w, v, IM).unwrap();
            assert!((mirrored.i_dq - Dq::new(p.i_dq.d, -p.i_dq.q)).norm() < 1e-12);
            if p.region != OperatingRegion::FieldWeakening || p.torque_limited {
                continue;
            }
            cases += 1;
            assert!((voltage(&m, p.i_dq.d, p.i_dq.q, w) - v).abs() < 1e-6, "on the limit");
            let (least, id, iq) = brute_least_current(&m, w, v, IM, p.torque).unwrap();
            assert!(
                p.i_dq.norm() <= least + 1e-4,
                "{n} rpm, {is} A: {:?} vs brute force ({id}, {iq})",
                p.i_dq
            );
            assert!(
                (p.i_dq.d - id).abs() < 1e-3,
                "{n} rpm, {is} A: {:?} vs brute force ({id}, {iq})",
                p.i_dq
            );
            worst = worst.max((p.i_dq.norm() - least).abs());
        }
    }
    println!("{cases} weakened points, largest |Δ|i|| against brute force {worst:.2e} A");
    assert!(cases >= 20);
}

/// The controller for `machine` at `Ts` = 100 µs, retuned by the preset's rule (`ωc Ts = 0.5`,
/// spacing 4), MTPA, with `fw`.
fn config(machine: Machine<f64>, fw: Option<FieldWeakening<f64>>) -> FocConfig<f64> {
    let tuning = Tuning { current_bandwidth: 0.5 / TS, speed_spacing: 4.0 };
    FocConfig::tuned(machine, VDC, TS, IM, tuning)
        .unwrap()
        .with_strategy(CurrentStrategy::Mtpa)
        .with_field_weakening(fw)
}

/// Sub-steps per sample at which the plant's current is checked and its torque and current averaged.
const SUB: usize = 10;

/// One sample on the rig: the controller's output, and the plant's torque and current averaged over it.
struct Sample {
    out: FocOutput<f64>,
    torque: f64,
    current: Dq<f64>,
}

/// The simulated Table III motor (linear magnetics, free rotor) on an inverter without dead time,
/// driven through `FocController::step` with the true angle and speed. Every sample is checked against
/// the limits: the sampled current and the plant's current at ten points within the sample stay
/// within `Im` (plus [`current_tolerance`]), the modulated voltage within the circle of the link.
struct Rig {
    foc: FocController<f64>,
    sim: Simulator<f64, Linear<f64>>,
    inverter: InverterParams<f64>,
    vdc: f64,
    ts: f64,
    tolerance: f64,
    /// Largest current seen (A) and largest share of the voltage circle used.
    worst: (f64, f64),
}

/// How far above `Im` the current may be seen at the sample period `ts` (A): the reference never is,
/// and the designed first-order loop does not overshoot; what remains is the current's ripple within
/// a sample (the held voltage turning against the rotor, ∝ `Ts`) and its lag behind a reference moving
/// along the circle. Measured: 0.8 mA at 100 µs, 69 mA at 500 µs (accelerating at `Im`, below base
/// speed: not field weakening's).
fn current_tolerance(ts: f64) -> f64 {
    if ts <= TS { 0.01 } else { 0.1 }
}

impl Rig {
    /// A 10 kHz carrier for `Ts` = 100 µs, the preset's 5 kHz for its 500 µs.
    fn new(config: FocConfig<f64>) -> Self {
        let p = MotorParams::chbeb2009();
        let ts = config.sample_time;
        Self {
            foc: FocController::new(config).unwrap(),
            sim: Simulator::new(p, Linear::new(&p), RotorMode::Free),
            inverter: InverterParams::new(VDC, 1.0 / ts, 0.0).unwrap(),
            vdc: VDC,
            ts,
            tolerance: current_tolerance(ts),
            worst: (0.0, 0.0),
        }
    }

    fn set_dc_link(&mut self, vdc: f64) {
        self.vdc = vdc;
        self.inverter = InverterParams::new(vdc, self.inverter.pwm_frequency(), 0.0).unwrap();
    }

    fn sample(&mut self, speed_ref: f64) -> Sample {
        let out = self.foc.step(measured(&self.sim, speed_ref, self.vdc)).unwrap();
        let share = out.v_ab.unwrap().norm() / (self.vdc / 3f64.sqrt());
        assert!(share <= 1.0 + 1e-12, "voltage {share} of the circle");
        let (mut torque, mut current, mut peak) = (0.0, Dq::new(0.0, 0.0), out.i_dq.norm());
        for _ in 0..SUB {
            self.sim.step_pwm(out.duties().unwrap(), &self.inverter, PwmMode::Averaged, self.ts / SUB as f64);
            torque += self.sim.torque() / SUB as f64;
            current = current + self.sim.currents_dq() * (1.0 / SUB as f64);
            peak = peak.max(self.sim.currents_dq().norm());
        }
        assert!(peak <= IM + self.tolerance, "current {peak} A at {:.4} s", self.sim.time());
        self.worst = (self.worst.0.max(peak), self.worst.1.max(share));
        Sample { out, torque, current }
    }

    /// Runs `seconds` at the speed reference `speed_ref` (rpm); the last sample.
    fn run(&mut self, speed_ref: f64, seconds: f64) -> Sample {
        let n = (seconds / self.ts).round() as usize;
        let mut last = self.sample(rpm(speed_ref));
        for _ in 1..n {
            last = self.sample(rpm(speed_ref));
        }
        last
    }

    fn speed_rpm(&self) -> f64 {
        to_rpm(self.sim.speed())
    }
}

/// What the controller is given, measured on the plant with the true angle and speed.
fn measured(sim: &Simulator<f64, Linear<f64>>, speed_ref: f64, dc_voltage: f64) -> FocInput<f64> {
    FocInput {
        i_ab: sim.currents().to_alpha_beta(),
        theta: sim.angle(),
        omega: sim.speed(),
        speed_ref,
        dc_voltage,
        v_injection: Default::default(),
    }
}

fn friction(n: f64) -> f64 {
    TABLE_III.friction * rpm(n) / NP
}

/// 8000 rpm, twice the rated speed, with rated power going to the load: 1382 W / 837.8 rad/s =
/// 1.650 N m, plus 0.720 N m of the motor's own friction, 2.370 N m in all (the motor can give
/// 3.23 N m there at 95 % of the voltage, 3.36 N m at all of it). Without field weakening the same
/// drive stops where MTPA runs out of voltage. Asked for more than it can reach, the drive says so,
/// and it comes back as soon as the request does (no windup).
#[test]
fn reaches_8000_rpm_at_rated_power() {
    let load = RATED_POWER / (rpm(8000.0) / NP);
    let mut rig = Rig::new(config(table_iii(), Some(FieldWeakening::recommended())));
    rig.sim.set_load(Load::constant(load));
    let (mut t_reach, mut mtpv_samples, mut t) = (None, 0, 0.0);
    while t < 2.0 {
        let s = rig.sample(rpm(8000.0));
        t += TS;
        if t_reach.is_none() && rig.speed_rpm() >= 0.99 * 8000.0 {
            t_reach = Some(t);
        }
        mtpv_samples += usize::from(s.out.field_weakening.unwrap().region == OperatingRegion::Mtpv);
    }
    // Steady state: mean torque over a sample = load + friction, speed on the reference.
    let mut mean = (0.0, Dq::new(0.0, 0.0), Dq::new(0.0, 0.0));
    let k = 1000;
    for _ in 0..k {
        let s = rig.sample(rpm(8000.0));
        mean.0 += s.torque / f64::from(k);
        mean.1 = mean.1 + s.current * (1.0 / f64::from(k));
        mean.2 = mean.2 + s.out.v_dq.unwrap() * (1.0 / f64::from(k));
        assert!((rig.speed_rpm() - 8000.0).abs() < 0.5, "{} rpm", rig.speed_rpm());
    }
    let last = rig.sample(rpm(8000.0));
    let fw = last.out.field_weakening.unwrap();
    let te = mean.0;
    let power = load * rpm(8000.0) / NP;
    println!(
        "8000 rpm reached (99 %) after {:.3} s ({mtpv_samples} samples at MTPV on the way); mean Te \
         {te:.3} N m (load {load:.3} + friction {:.3}), load power {power:.0} W = {:.1} % of rated; \
         region {:?}, reference ({:.3}, {:.3}) A, mean current ({:.3}, {:.3}) A, |v| {:.1} V = {:.3} of the \
         circle, budget {:.1} V, max torque {:.3} N m; worst |i| {:.4} A, worst voltage share {:.4}",
        t_reach.unwrap(),
        friction(8000.0),
        100.0 * power / RATED_POWER,
        fw.region,
        last.out.i_dq_ref.d,
        last.out.i_dq_ref.q,
        mean.1.d,
        mean.1.q,
        last.out.v_ab.unwrap().norm(),
        last.out.v_ab.unwrap().norm() / CIRCLE,
        fw.voltage_budget,
        fw.max_torque,
        rig.worst.0,
        rig.worst.1
    );
    assert!((te - load - friction(8000.0)).abs() < 0.01 * te, "torque {te}");
    assert!(load >= 1.56 && power >= 0.9 * RATED_POWER);
    assert_eq!((fw.region, fw.torque_limited), (OperatingRegion::FieldWeakening, false));
    assert!(!last.out.speed_limited() && !last.out.voltage_limited);

    // The voltage-ellipse solution: the mean current must be the least current that gives the mean
    // torque within the mean voltage on the steady-state model (brute force along the torque curve).
    // The controller knows neither: it regulates the *sampled* current (0.09 A away from the mean,
    // the hold's ripple) onto its model's solution for the *planned* voltage, which the feedback has
    // trimmed until 95 % of the circle is used. Agreement is limited by that ripple, which makes the
    // mean torque differ from the torque of the mean current by (Ld − Lq)·cov(id, iq), by the brute
    // force's 1e-5 A and by the plant's integration: 1.7 mA measured, 5 mA allowed.
    let m = table_iii();
    let w = rpm(8000.0);
    let (least, id, iq) = brute_least_current(&m, w, mean.2.norm(), IM, te).unwrap();
    let off = (Dq::new(id, iq) - mean.1).norm();
    println!(
        "ellipse solution for {te:.4} N m within {:.2} V: ({id:.4}, {iq:.4}) A, |i| {least:.4} A; measured \
         mean ({:.4}, {:.4}) A, {:.1} mA away; torque of the mean current {:.4} N m; model voltage of the \
         mean current {:.2} V",
        mean.2.norm(),
        mean.1.d,
        mean.1.q,
        1e3 * off,
        torque(&m, mean.1.d, mean.1.q),
        voltage(&m, mean.1.d, mean.1.q, w)
    );
    assert!(off < 5e-3);

    // Asked for 12000 rpm the drive cannot get there: it creeps up to where the largest torque meets
    // the load (the margin closing as the speed rises), at MTPV, and says so at every sample.
    let mut limited = 0;
    for _ in 0..(3.0 / TS) as usize {
        limited += usize::from(rig.sample(rpm(12000.0)).out.speed_limited());
    }
    let s = rig.sample(rpm(12000.0));
    let fw = s.out.field_weakening.unwrap();
    let top = rig.speed_rpm();
    println!(
        "asked for 12000 rpm: {top:.0} rpm after 3 s, {:?}, torque {:.3} N m (max {:.3} N m by the model) \
         for load + friction {:.3} N m; speed limited at {limited} samples of {}",
        fw.region,
        s.torque,
        fw.max_torque,
        load + friction(top),
        (3.0 / TS) as usize
    );
    assert!(s.out.speed_limited() && fw.torque == fw.max_torque && fw.region == OperatingRegion::Mtpv);
    assert!((9000.0..12000.0).contains(&top) && limited as f64 > 0.99 * 3.0 / TS);
    // No windup: while limited the speed PI tracked the torque it got, so when the reference drops
    // below the speed the torque reverses at the very next sample.
    let s = rig.sample(rpm(8000.0));
    let fw = s.out.field_weakening.unwrap();
    println!("reference back to 8000 rpm: torque {:.3} N m at the first sample", fw.torque);
    assert!(fw.torque < 0.0);
    let mut lowest = f64::INFINITY;
    for _ in 0..(1.5 / TS) as usize {
        rig.sample(rpm(8000.0));
        lowest = lowest.min(rig.speed_rpm());
    }
    println!("back at {:.1} rpm, lowest {lowest:.1} rpm", rig.speed_rpm());
    assert!((rig.speed_rpm() - 8000.0).abs() < 0.5 && lowest > 8000.0 - 20.0);
    println!("worst |i| over the whole run {:.4} A, voltage share {:.6}", rig.worst.0, rig.worst.1);

    // Without field weakening: MTPA runs out of voltage short of the reference (the d-first limit and
    // MTPA's −5.6 A at Im weaken the field a little by accident), and nothing says why.
    let mut rig = Rig::new(config(table_iii(), None));
    rig.sim.set_load(Load::constant(load));
    let s = rig.run(8000.0, 2.0);
    println!(
        "without field weakening: {:.0} rpm, voltage limited {}, no status ({:?})",
        rig.speed_rpm(),
        s.out.voltage_limited,
        s.out.field_weakening
    );
    assert!(rig.speed_rpm() < 7500.0 && s.out.field_weakening.is_none() && !s.out.speed_limited());
}

/// From standstill to twice base speed and back at constant power: the reference ramps 0 → 8000 rpm in
/// 3 s, holds 0.5 s, ramps back to 0 in 3 s and holds 0.5 s, against a load of rated power above base
/// speed, `TL = P/Ω` (3.3 N m below it). The acceleration (0.81 N m at 2.9e-3 kg m²) is on top, so at
/// the top of the ramp the motor needs 3.18 N m of its 3.23 N m; on the way down the load brakes more
/// than the ramp needs and the motor drives lightly. No overcurrent, and the speed follows to within
/// 0.25 % of 8000 rpm throughout.
#[test]
fn from_zero_to_twice_base_speed_and_back_at_constant_power() {
    let mut rig = Rig::new(config(table_iii(), Some(FieldWeakening::recommended())));
    let base = rpm(4000.0) / NP;
    let (ramp, hold) = (3.0, 0.5);
    let reference = |t: f64| {
        if t < ramp {
            8000.0 * t / ramp
        } else if t < ramp + hold {
            8000.0
        } else if t < 2.0 * ramp + hold {
            8000.0 * (1.0 - (t - ramp - hold) / ramp)
        } else {
            0.0
        }
    };
    let (mut worst, mut at, mut limited, mut regions) = (0.0_f64, 0.0, 0, [0usize; 3]);
    // After the first 50 ms: at standstill the load acts before any current has built up.
    let mut running = 0.0_f64;
    let n = (2.0 * (ramp + hold) / TS).round() as usize;
    for k in 0..n {
        let t = k as f64 * TS;
        let mech = (rig.sim.speed() / NP).abs().max(base);
        rig.sim.set_load(Load::constant(RATED_POWER / mech));
        let r = reference(t);
        let out = rig.sample(rpm(r)).out;
        let err = (rig.speed_rpm() - reference(t + TS)).abs();
        if err > worst {
            (worst, at) = (err, t);
        }
        if t > 0.05 {
            running = running.max(err);
        }
        limited += usize::from(out.speed_limited());
        let fw = out.field_weakening.unwrap();
        match fw.region {
            OperatingRegion::Base => regions[0] += 1,
            OperatingRegion::FieldWeakening => regions[1] += 1,
            OperatingRegion::Mtpv => regions[2] += 1,
            r => panic!("{r:?} at {t} s"),
        }
    }
    println!(
        "0 → 8000 → 0 rpm at {RATED_POWER:.0} W: largest speed error {worst:.1} rpm at {at:.3} s, {running:.1} rpm after 50 ms; samples in \
         base / field weakening / MTPV {regions:?}, speed limited {limited}; worst |i| {:.4} A, voltage share \
         {:.4}",
        rig.worst.0, rig.worst.1
    );
    assert!(worst < 0.0025 * 8000.0);
    assert!(regions[1] > 10_000);
}

/// The response to the DC link stepping from 316 V to 250 V at 4000 rpm under rated torque (3.3 N m):
/// (largest error of id or iq relative to its reference, time after which both stay within 5 %,
/// lowest speed, the last sample).
fn dc_link_step(rig: &mut Rig) -> (f64, f64, f64, Sample) {
    rig.sim.set_load(Load::constant(TABLE_III.rated_torque - friction(4000.0)));
    let before = rig.run(4000.0, 1.0);
    assert!((rig.speed_rpm() - 4000.0).abs() < 0.1);
    rig.set_dc_link(250.0);
    let (mut worst, mut last_out, mut lowest) = (0.0_f64, None, f64::INFINITY);
    let n = (0.1 / rig.ts) as usize;
    let mut s = before;
    for k in 0..n {
        s = rig.sample(rpm(4000.0));
        let (i, r) = (s.out.i_dq, s.out.i_dq_ref);
        let e = ((i.d - r.d) / r.d).abs().max(((i.q - r.q) / r.q).abs());
        worst = worst.max(e);
        if e > 0.05 {
            last_out = Some(k);
        }
        lowest = lowest.min(rig.speed_rpm());
    }
    (worst, last_out.map_or(0.0, |k| (k + 1) as f64 * rig.ts), lowest, s)
}

/// The DC link steps from 316 V to 250 V at 4000 rpm under rated torque. At 316 V MTPA fits (163 V
/// of the 182 V circle); at 250 V the circle is 144 V and the operating point does not fit: the
/// reference moves at once, at the sample that measures the new link, to the field-weakening point of
/// the same torque (id from −1.5 A to −4.3 A). The current cannot jump there (the first sample's error
/// is the step itself, 64 % of the new id), but it is back within 5 % of its reference, on both axes,
/// after 1.1 ms, well inside the 20 ms asked for, and the speed dips by 2 rpm. Without field weakening
/// the currents never get back: the controller is voltage limited at every sample, iq 40 % short.
#[test]
fn dc_link_sag_at_4000_rpm_under_rated_torque() {
    let mut rig = Rig::new(config(table_iii(), Some(FieldWeakening::recommended())));
    let (worst, recovered, lowest, s) = dc_link_step(&mut rig);
    let fw = s.out.field_weakening.unwrap();
    println!(
        "316 → 250 V with field weakening: largest error {:.0} %, within 5 % from {:.1} ms, lowest speed \
         {lowest:.1} rpm; then {:?}, reference ({:.3}, {:.3}) A, current ({:.3}, {:.3}) A, |v| {:.1} V of \
         {:.1} V; worst |i| {:.3} A",
        100.0 * worst,
        1e3 * recovered,
        fw.region,
        s.out.i_dq_ref.d,
        s.out.i_dq_ref.q,
        s.out.i_dq.d,
        s.out.i_dq.q,
        s.out.v_ab.unwrap().norm(),
        250.0 / 3f64.sqrt(),
        rig.worst.0
    );
    assert!(recovered < 2e-3, "recovered after {recovered} s");
    assert!(lowest > 4000.0 - 5.0);
    assert_eq!(fw.region, OperatingRegion::FieldWeakening);
    assert!((s.torque - TABLE_III.rated_torque).abs() < 0.01 * TABLE_III.rated_torque);

    let mut rig = Rig::new(config(table_iii(), None));
    let (worst, recovered, lowest, s) = dc_link_step(&mut rig);
    println!(
        "316 → 250 V without: largest error {:.0} %, still out of 5 % at {:.1} ms, lowest speed {lowest:.1} \
         rpm; reference ({:.3}, {:.3}) A, current ({:.3}, {:.3}) A, voltage limited {}",
        100.0 * worst,
        1e3 * recovered,
        s.out.i_dq_ref.d,
        s.out.i_dq_ref.q,
        s.out.i_dq.d,
        s.out.i_dq.q,
        s.out.voltage_limited
    );
    assert!(recovered > 0.099 && s.out.voltage_limited);

    // The preset (Ts = 500 µs, 5 kHz): 4000 rpm is 6 samples per electrical turn, and the sampled
    // current is far from the mean one, but the step is handled the same way.
    let preset = FocConfig::chbeb2009().with_strategy(CurrentStrategy::Mtpa);
    let mut rig = Rig::new(preset.with_field_weakening(Some(FieldWeakening::recommended())));
    let (worst, recovered, lowest, s) = dc_link_step(&mut rig);
    println!(
        "316 → 250 V at Ts = 500 µs: largest error {:.0} %, within 5 % from {:.1} ms, lowest speed \
         {lowest:.1} rpm; reference ({:.3}, {:.3}) A, current ({:.3}, {:.3}) A, mean torque {:.3} N m; worst |i| {:.3} A",
        100.0 * worst,
        1e3 * recovered,
        s.out.i_dq_ref.d,
        s.out.i_dq_ref.q,
        s.out.i_dq.d,
        s.out.i_dq.q,
        s.torque,
        rig.worst.0
    );
    assert!(recovered < 20e-3 && lowest > 4000.0 - 10.0);
}

/// Duties of the controller before field weakening existed, as bits: built from the parent commit of
/// field weakening, and rebuilt (`SENSORLESS_BLESS=1` prints them) each time the plant or the rotations
/// changed by ulps since (the plant's angle-sum steps and mechanics by reciprocals, the series `sin_cos`
/// of `Rotation::new`): the anti-windup at the voltage limit turns one ulp into 7e-5 of duty within 1200
/// samples. That such a change is one of ulps shows in the open-loop pins of `tests/current_control.rs`.
/// (sample, duties a, b, c, voltage limited), for the run of [`pinned_run`].
type Pinned = (usize, [u64; 3], bool);

/// Accelerates the motor to 4000 rpm against rated torque with MTPA and no field weakening, stepping
/// the link to 250 V at 0.6 s, and compares the duties at `pins` with those of the earlier controller;
/// the samples include voltage-limited ones (the start, and after the step), where the current
/// controller's anti-windup acts.
fn pinned_run(config: FocConfig<f64>, pins: &[Pinned]) {
    let p = MotorParams::chbeb2009();
    let ts = config.sample_time;
    let pwm = 1.0 / ts;
    let mut foc = FocController::new(config).unwrap();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    let (mut vdc, mut inverter) = (VDC, InverterParams::new(VDC, pwm, 0.0).unwrap());
    sim.set_load(Load::constant(3.3 - 8.6e-4 * rpm(4000.0) / NP));
    let last = pins.last().unwrap().0;
    let mut pins = pins.iter().peekable();
    for k in 0..=last {
        if k == (0.6 / ts) as usize {
            vdc = 250.0;
            inverter = InverterParams::new(vdc, pwm, 0.0).unwrap();
        }
        let out = foc.step(measured(&sim, rpm(4000.0), vdc)).unwrap();
        let d = out.duties().unwrap();
        if let Some(&(_, bits, limited)) = pins.next_if(|p| p.0 == k) {
            let now = [d.a.to_bits(), d.b.to_bits(), d.c.to_bits()];
            if std::env::var_os("SENSORLESS_BLESS").is_some() {
                println!("({k}, [{:#x}, {:#x}, {:#x}], {}),", now[0], now[1], now[2], out.voltage_limited);
            } else {
                assert_eq!(now, bits, "sample {k}");
                assert_eq!(out.voltage_limited, limited, "sample {k}");
            }
            assert_eq!(out.field_weakening, None);
        }
        sim.step_pwm(d, &inverter, PwmMode::Averaged, ts);
    }
}

/// With field weakening off the controller is, to the bit, the one before field weakening was added:
/// at 100 µs (the rig's tuning) and with the preset, through the start at the current limit, the
/// voltage limit near base speed and the DC-link step.
#[test]
fn without_field_weakening_the_outputs_are_those_of_the_earlier_controller() {
    let at_100_us: [Pinned; 9] = [
        (0, [0x3f997be86455ceb0, 0x3fef3420bcdd518a, 0x3fcd7694617e93e0], true),
        (1, [0x3fc8d8119253b0fa, 0x3fe9c9fb9b6b13c2, 0x3fd3fa70697836fd], false),
        (100, [0x3fdc38838ff10f67, 0x3fe1e3be3807784d, 0x3fdd146ec7aa0a56], false),
        (2000, [0x3fe357d763d42889, 0x3fefcc4bd304a3f6, 0x3f79da167dae0500], false),
        (5999, [0x3fe59e90c353873e, 0x3fefaae8c00ab7f0, 0x3f8545cffd520420], true),
        (6000, [0x3fe16f28273748a1, 0x3feffa82d93dca3a, 0x3f45f49b08d71800], true),
        (6001, [0x3fd94c8e61a73f48, 0x3fefe1f462888478, 0x3f6e0b9d777b8800], true),
        (6050, [0x3fefff23a4f8c9f8, 0x3f1b8b60e6c11000, 0x3fdedd2045355a61], true),
        (6999, [0x3f90e5d3eb0ce210, 0x3fe70f9945d33147, 0x3fef78d160a798f0], true),
    ];
    pinned_run(config(table_iii(), None), &at_100_us);
    let preset: [Pinned; 8] = [
        (0, [0x3fd838aa71c1263f, 0x3fe79fdb50f19030, 0x3fd0c0495e1cdfa0], false),
        (1, [0x3fda63a13b556ad1, 0x3fe54a91882cca92, 0x3fd56adcefa66add], false),
        (100, [0x3fe51b42e08ac4da, 0x3fd5c97a3eea764d, 0x3fdfc2d7906bfe10], false),
        (1199, [0x3fed5cdf847ebfec, 0x3fb51903dc0a009c, 0x3fd1335d35dd6060], false),
        (1200, [0x3fee945046b42dd8, 0x3feb6a867924a06d, 0x3fa6bafb94bd2280], true),
        (1201, [0x3fd05d53f217b510, 0x3fed601528a286e8, 0x3fb4ff56baebc8c0], false),
        (1210, [0x3fe7db6a05cf7314, 0x3f95024bbda97930, 0x3fef57eda212b436], true),
        (1399, [0x3fdbf708f54c4982, 0x3feff5219e813274, 0x3f55bcc2fd9b1800], true),
    ];
    pinned_run(FocConfig::chbeb2009().with_strategy(CurrentStrategy::Mtpa), &preset);
}

/// Below base speed field weakening changes nothing: the reference is the strategy's to the bit, and
/// so are the duties while the voltage limit does not act (when it does, as on a large current step,
/// an axis it cuts holds its integrator instead of tracking, see `foc_controller::current`); the
/// status reports the base region.
#[test]
fn below_base_speed_field_weakening_gives_the_same_outputs() {
    let mut off = Rig::new(config(table_iii(), None));
    let mut on = Rig::new(config(table_iii(), Some(FieldWeakening::recommended())));
    for rig in [&mut off, &mut on] {
        rig.sim.set_load(Load::constant(2.0));
    }
    for k in 0..5000 {
        let r = rpm(2500.0 * (1.0 - (-(k as f64) * TS / 0.1).exp()));
        let (a, b) = (off.sample(r).out, on.sample(r).out);
        assert_eq!(a, FocOutput { field_weakening: None, ..b }, "sample {k}");
        let fw = b.field_weakening.unwrap();
        assert!(fw.region == OperatingRegion::Base && !b.speed_limited());
    }
}

/// The feedback against a model error: the controller's ψf 10 % below the motor's (a magnet colder
/// than the data). The feedforward alone plans too little flux reduction and stays on the voltage
/// limit (losing the current's control); with the feedback the planned voltage is trimmed until 95 %
/// of the circle is used, as with the exact model, and the current is the exact model's.
#[test]
fn the_feedback_corrects_a_model_error() {
    let run = |psi_scale: f64, feedback_gain: f64| {
        let mut m = table_iii();
        m.psi_f *= psi_scale;
        let fw = FieldWeakening { feedback_gain, ..FieldWeakening::recommended() };
        let mut rig = Rig::new(config(m, Some(fw)));
        rig.sim.set_load(Load::constant(RATED_POWER / (rpm(8000.0) / NP)));
        rig.run(8000.0, 2.0);
        // Then 0.5 s in steady state, counting the samples at the voltage limit.
        let mut limited = 0;
        for _ in 0..(0.5 / TS) as usize {
            limited += usize::from(rig.sample(rpm(8000.0)).out.voltage_limited);
        }
        let s = rig.sample(rpm(8000.0));
        let share = s.out.v_ab.unwrap().norm() / CIRCLE;
        println!(
            "ψf × {psi_scale}, feedback {feedback_gain}/s: {:.0} rpm, current ({:.3}, {:.3}) A, voltage share \
             {share:.3}, budget {:.1} V, voltage limited at {limited} of the last 5000 samples; worst |i| {:.4} A",
            rig.speed_rpm(),
            s.out.i_dq.d,
            s.out.i_dq.q,
            s.out.field_weakening.unwrap().voltage_budget,
            rig.worst.0
        );
        (s.out, share, limited)
    };
    let (exact, exact_share, _) = run(1.0, 20.0);
    let (trimmed, share, trimmed_limited) = run(0.9, 20.0);
    let (alone, alone_share, limited) = run(0.9, 0.0);
    assert!((exact_share - 0.95).abs() < 1e-3 && (share - 0.95).abs() < 1e-3 && trimmed_limited == 0);
    assert!((trimmed.i_dq - exact.i_dq).norm() < 0.01, "{:?} vs {:?}", trimmed.i_dq, exact.i_dq);
    assert!(alone_share > 0.999 && alone.voltage_limited && limited == 5000);
}

/// Field weakening on the hysteresis controller (h = 0.5 A, comparators ticked every 1 µs, a sample
/// every 100 µs): it has no voltage command, so the feedforward plans as for the dq PI and the
/// feedback reads the mean voltage of its ticks (`applied_voltage`). At 6000 rpm with 1.5 N m of load
/// the reference is on the voltage limit and the current stays within the band the comparators hold
/// (±h, plus the tick's slip) around it, as below base speed.
#[test]
fn field_weakening_runs_on_the_hysteresis_controller() {
    let p = MotorParams::chbeb2009();
    let band = HysteresisController::new(HysteresisConfig { band: 0.5, max_current: IM }).unwrap();
    let cfg = config(table_iii(), Some(FieldWeakening::recommended()));
    let mut foc = FocController::with_current_controller(cfg, band).unwrap();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    sim.set_speed(rpm(6000.0));
    sim.set_load(Load::constant(1.5));
    let dt = 1e-6;
    let (mut worst, mut regions, mut speed_err) = (0.0_f64, [0usize; 2], 0.0_f64);
    let mut last = None;
    for k in 0..3000 {
        let out = foc.step(measured(&sim, rpm(6000.0), VDC)).unwrap();
        for _ in 0..100 {
            let state = foc.tick(sim.currents(), dt).unwrap().unwrap();
            sim.step_switch_state(state, VDC, dt);
            // The band is per phase: the largest phase error against the reference turned with the rotor.
            let reference = out.i_dq_ref.to_alpha_beta(sim.angle()).to_abc();
            let e = (reference - sim.currents()).to_array().iter().fold(0.0_f64, |m, x| m.max(x.abs()));
            assert!(sim.currents_dq().norm() <= IM);
            if k >= 500 {
                worst = worst.max(e);
            }
        }
        if k >= 500 {
            speed_err = speed_err.max((to_rpm(sim.speed()) - 6000.0).abs());
            match out.field_weakening.unwrap().region {
                OperatingRegion::Base => regions[0] += 1,
                OperatingRegion::FieldWeakening => regions[1] += 1,
                r => panic!("{r:?}"),
            }
        }
        last = Some(out);
    }
    let out = last.unwrap();
    println!(
        "hysteresis at 6000 rpm: reference ({:.3}, {:.3}) A, largest phase error {:.3} A = {:.2} h, speed \
         within {speed_err:.2} rpm, base / field weakening samples {regions:?}, budget {:.1} V",
        out.i_dq_ref.d,
        out.i_dq_ref.q,
        worst,
        worst / 0.5,
        out.field_weakening.unwrap().voltage_budget
    );
    assert!(regions[0] == 0 && worst < 1.1 * 0.5 && speed_err < 2.0);
}

/// Bad settings are refused by name at construction; bad inputs of the pure reference are typed
/// errors.
#[test]
fn invalid_settings_and_inputs_are_named() {
    let with = |fw: FieldWeakening<f64>| FocController::new(config(table_iii(), Some(fw))).map(|_| ());
    let good = FieldWeakening::recommended();
    for (fw, field) in [
        (FieldWeakening { voltage_fraction: 0.4, ..good }, "field_weakening.voltage_fraction"),
        (FieldWeakening { voltage_fraction: 1.01, ..good }, "field_weakening.voltage_fraction"),
        (FieldWeakening { voltage_fraction: f64::NAN, ..good }, "field_weakening.voltage_fraction"),
        (FieldWeakening { feedback_gain: -1.0, ..good }, "field_weakening.feedback_gain"),
        (FieldWeakening { feedback_gain: 2.0 / TS, ..good }, "field_weakening.feedback_gain"),
        (FieldWeakening { feedback_gain: f64::INFINITY, ..good }, "field_weakening.feedback_gain"),
    ] {
        assert_eq!(with(fw).unwrap_err().field, field, "{fw:?}");
    }
    assert!(with(FieldWeakening { voltage_fraction: 0.5, feedback_gain: 1.0 / TS }).is_ok());
    let fw = FieldWeakeningReference::new(&table_iii(), CurrentStrategy::ZeroD).unwrap();
    assert_eq!(fw.point(f64::NAN, 1.0, 100.0, IM).unwrap_err().field, "amplitude");
    assert_eq!(fw.point(1.0, f64::INFINITY, 100.0, IM).unwrap_err().field, "omega");
    assert_eq!(fw.point(1.0, 1.0, -1.0, IM).unwrap_err().field, "voltage");
    assert_eq!(fw.point(1.0, 1.0, 100.0, 0.0).unwrap_err().field, "max_current");
    // An amplitude beyond the limit is held to it.
    assert_eq!(fw.point(40.0, 1.0, 100.0, IM).unwrap(), fw.point(IM, 1.0, 100.0, IM).unwrap());
}

/// Where no current within the limit fits the voltage (here a motor with ψf/Ld = 11.2 A driven with
/// Im = 8 A, far above the speed its magnet flux allows), the reference is the current of least
/// voltage on the circle: full demagnetising current, no torque to speak of, flagged.
#[test]
fn beyond_reach_the_reference_holds_the_voltage_down() {
    let m = table_iii();
    let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
    let (im, w) = (8.0, rpm(20000.0));
    let p = fw.point(im, w, CIRCLE, im).unwrap();
    println!(
        "20000 rpm, Im = 8 A: {:?} at ({:.3}, {:.3}) A, |v| {:.1} V",
        p.region,
        p.i_dq.d,
        p.i_dq.q,
        voltage(&m, p.i_dq.d, p.i_dq.q, w)
    );
    assert_eq!((p.region, p.torque_limited, p.max_torque), (OperatingRegion::Overspeed, true, 0.0));
    assert!((p.i_dq.norm() - im).abs() < 1e-9 && p.i_dq.d < -7.9);
    // Nothing on the circle needs less voltage (sampled every 0.1°).
    let least = (0..3600)
        .map(|k| f64::from(k) * core::f64::consts::TAU / 3600.0)
        .map(|a| voltage(&m, im * a.cos(), im * a.sin(), w))
        .fold(f64::INFINITY, f64::min);
    assert!(voltage(&m, p.i_dq.d, p.i_dq.q, w) < least + 0.05, "{least}");
}

/// The reference in `f32` agrees with `f64` across the speed range (to 1e-4 A: the MTPV peak is found
/// as the root of the torque's slope, not from its flat top), and the `f32` controller reaches
/// 8000 rpm on the `f64` plant.
#[test]
fn f32_agrees_with_f64() {
    let m = table_iii();
    let m32 = Machine {
        rs: m.rs as f32,
        ld: m.ld as f32,
        lq: m.lq as f32,
        psi_f: m.psi_f as f32,
        pole_pairs: 5.0,
        inertia: m.inertia as f32,
    };
    let (r64, r32) = (
        FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap(),
        FieldWeakeningReference::new(&m32, CurrentStrategy::Mtpa).unwrap(),
    );
    let (mut worst_i, mut worst_t) = (0.0_f64, 0.0_f64);
    for n in (0..=24).map(|k| 500.0 * f64::from(k)) {
        for is in [-15.0, -6.0, -1.0, 0.0, 1.0, 6.0, 15.0] {
            let a = r64.point(is, rpm(n), CIRCLE, IM).unwrap();
            let b = r32.point(is as f32, rpm(n) as f32, CIRCLE as f32, IM as f32).unwrap();
            assert_eq!(a.region, b.region, "{n} rpm, {is} A");
            worst_i = worst_i.max((a.i_dq.d - f64::from(b.i_dq.d)).hypot(a.i_dq.q - f64::from(b.i_dq.q)));
            worst_t = worst_t.max((a.torque - f64::from(b.torque)).abs());
        }
    }
    println!("f32 against f64: largest current difference {worst_i:.2e} A, torque {worst_t:.2e} N m");
    assert!(worst_i < 1e-4 && worst_t < 1e-4);

    let p = MotorParams::chbeb2009();
    let tuning = Tuning { current_bandwidth: 0.5 / TS as f32, speed_spacing: 4.0 };
    let cfg = FocConfig::tuned(m32, VDC as f32, TS as f32, IM as f32, tuning)
        .unwrap()
        .with_strategy(CurrentStrategy::Mtpa)
        .with_field_weakening(Some(FieldWeakening::recommended()));
    let mut foc = FocController::new(cfg).unwrap();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    let inverter = InverterParams::new(VDC, 10e3, 0.0).unwrap();
    sim.set_load(Load::constant(RATED_POWER / (rpm(8000.0) / NP)));
    for _ in 0..(2.0 / TS) as usize {
        let ab = sim.currents().to_alpha_beta();
        let input = FocInput {
            i_ab: pmsm_model::frames::AlphaBeta::new(ab.alpha as f32, ab.beta as f32),
            theta: sim.angle() as f32,
            omega: sim.speed() as f32,
            speed_ref: rpm(8000.0) as f32,
            dc_voltage: VDC as f32,
            v_injection: Default::default(),
        };
        let d = foc.step(input).unwrap().duties().unwrap();
        sim.step_pwm(
            pmsm_model::frames::Abc::new(f64::from(d.a), f64::from(d.b), f64::from(d.c)),
            &inverter,
            PwmMode::Averaged,
            TS,
        );
        assert!(sim.currents_dq().norm() <= IM + 0.01);
    }
    println!("f32 controller: {:.1} rpm after 2 s", to_rpm(sim.speed()));
    assert!((to_rpm(sim.speed()) - 8000.0).abs() < 1.0);
}
