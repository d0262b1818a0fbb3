//! `gallery`: every scenario preset run and drawn, the detector sweep drawn, and the Markdown page that
//! shows them with what to see in each (the workspace's `docs/gallery.md`, its figures in
//! `docs/figures/`). One command regenerates it all; the page is written by it, never by hand.

use crate::config::{Magnetics, Preset};
use crate::detect::{self, SweepArgs};
use crate::figures::png;
use crate::output::Staging;
use crate::run::{self, Outcome};
use clap::ValueEnum;
use sensorless_drive::PhaseKind;
use sensorless_sim::{Summary, Trace};
use serde::Serialize;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The file of the detector sweep's figure.
pub(crate) const DETECTION_FIGURE: &str = "detection.png";

/// The figure file of `preset`.
pub(crate) fn figure_file(preset: Preset) -> String {
    format!("{}.png", preset.name())
}

/// Every figure file the gallery writes, in page order.
pub(crate) fn files() -> Vec<String> {
    let mut out: Vec<String> = Preset::value_variants().iter().map(|p| figure_file(*p)).collect();
    out.push(DETECTION_FIGURE.to_string());
    out
}

/// The sweep of the gallery's detector figure (as `detect --step-deg 2 --trials 5`).
fn sweep_args() -> SweepArgs {
    SweepArgs {
        step_deg: 2.0,
        noise_ma: vec![0.0, 20.0, 50.0],
        trials: 5,
        models: vec![Magnetics::Saturating],
        threads: crate::threads(),
    }
}

/// What to look at in each scenario's figure.
fn what_to_see(p: Preset) -> &'static str {
    match p {
        Preset::Paper => {
            "The close-up shows the motion check's shorts finding no current (the rotor is at rest), then \
             the pulse test: 32 sets of short pulses whose peaks differ only by the saliency (and give the \
             estimator Ld and Lq), and long pulses whose opposite pairs differ by the magnet's saturation. From the seed on the angle error stays \
             inside the ±2° band, and the load step at 0.3 s shows in iq and the torque, hardly in the angle \
             error."
        }
        Preset::Fig5 => {
            "Without a pulse test the EKF starts from the true angle: the angle error stays inside the ±2° \
             band, and the windowed NIS mean settles between its bounds once the start-up transient is over."
        }
        Preset::Fig6 => {
            "Seeded 90° off at standstill, the estimate recovers within 20 ms: the equation of motion ties \
             the speed to the torque of the misplaced current, so the rotor's acceleration is seen. (The \
             paper's 4-state EKF, `[ekf] adaptive = false`, does not recover: its windowed NIS mean climbs \
             through the divergence limit and the drive faults, and the restart's motion check finds the \
             rotor.)"
        }
        Preset::Standstill => {
            "A start from 57° against a load that grows with speed: the detection and the start-up are \
             those of the paper's experiment, and iq and the torque follow the load up."
        }
        Preset::WrongPolarity => {
            "Seeded with the wrong polarity, the controller pushes the rotor the wrong way until a protection \
             (named in the strip) faults the drive; the restart's motion check catches the rotor turning \
             backwards (close-up) and the drive brings it forwards."
        }
        Preset::Steps => {
            "On the step to 4000 rpm iq sits at the current limit and the voltage climbs to the limit line \
             (modulation index 1), where the speed loop accelerates no further than the voltage allows; the \
             rated load at 4000 rpm then keeps the voltage close to the limit."
        }
        Preset::LoadStep => {
            "The rated load step at 0.3 s: the speed dips and recovers, iq steps up to carry the torque, and \
             the angle error moves by a fraction of a degree."
        }
        Preset::Reversal => {
            "The reversal crosses zero speed, where the back-EMF the EKF observes vanishes: the angle error \
             moves by less than the ±2° band through the crossing, and the load, proportional to speed, turns \
             with it."
        }
        Preset::Mismatch => {
            "With the EKF's magnet flux 10 % high, at 1000 rpm (below the split speed, where the adaptive \
             estimator learns Rs and holds the magnet) the resistance takes up what the magnet's error does \
             to the q voltage: the angle's bias is a few tenths of a degree and the speed is held. (On the \
             4-state EKF the bias is a few degrees, the true speed runs above the reference and the NIS \
             mean sits far above its consistent bounds.)"
        }
        Preset::LowSpeed => {
            "At 100 rpm under rated torque the back-EMF is small: the angle error is noisier than at \
             1000 rpm, and the negative low-speed id (against the dead time's voltage error) shows in the \
             currents."
        }
        Preset::FlyingStart => {
            "The rotor coasts backwards when the drive starts: the motion check's shorts drive a current \
             (close-up) that tells the speed and angle, no pulse test follows, and the EKF seeded with them \
             brings the rotor through zero to +1000 rpm."
        }
        Preset::Windmill => {
            "The active load holds the rotor at −1500 rpm: the motion check catches it turning (close-up), \
             and the drive reverses it against a load torque that grows with the speed."
        }
        Preset::TripRestart => {
            "The sensor glitch trips the overcurrent protection; with the gates off the rotor coasts, the \
             restart's motion check catches it still turning, and the drive returns to 2000 rpm without a \
             pulse test."
        }
        Preset::ZeroSpeed => {
            "At standstill the back-EMF is gone and the angle comes from the saliency tracker: the square \
             wave on the d axis shows as the band of id, the angle error stays within a few degrees through \
             the load steps at 1, 4 and 6 s although the EKF's resistance and magnet flux are wrong, and \
             the speed dips briefly at each step."
        }
        Preset::Creep => {
            "Creeping at ±30 rpm under rated torque on the saliency tracker: the reversals cross zero under \
             load, the angle error stays within a few degrees, and iq carries the load throughout."
        }
        Preset::FieldWeakening => {
            "Above base speed the voltage rides its limit line while id goes negative to weaken the field; \
             at 8000 rpm the load takes the rated power. The current stays within its limit and the angle \
             error within a fraction of a degree on the way up, at 8000 rpm and back down; near standstill \
             at the end the saliency tracker takes over again."
        }
        Preset::DcSag => {
            "At the sag the voltage limit line drops with the link: id steps further negative within \
             milliseconds to keep the voltage inside the smaller circle, iq keeps carrying the load, and the \
             speed and the angle error hardly move."
        }
    }
}

/// What happened in the run, in numbers, from its summary.
fn facts(trace: &Trace) -> String {
    let s: &Summary = &trace.summary;
    let mut parts = vec![format!("ends {}", Outcome::of(s).name())];
    for f in &s.faults {
        parts.push(format!("fault `{}` at {:.3} s", f.reason.name(), f.t));
    }
    let restarts = trace
        .records
        .windows(2)
        .filter(|w| w[0].phase == PhaseKind::Fault && w[1].phase != PhaseKind::Fault)
        .count();
    if restarts > 0 {
        parts.push(format!("{restarts} restart{}", if restarts == 1 { "" } else { "s" }));
    }
    for d in &s.detections {
        match d.error_deg {
            Some(e) => {
                parts.push(format!("pulse test at {:.1} ms: {} pulses, error {e:+.1}°", d.t * 1e3, d.pulses))
            }
            None => parts.push(format!("pulse test at {:.1} ms: no full angle", d.t * 1e3)),
        }
    }
    for c in s.catches.iter().filter(|c| c.verdict == "turning") {
        let found = c.speed_found_rpm.map_or(String::new(), |n| format!(" at {n:.0} rpm"));
        let err = c.angle_error_deg.map_or(String::new(), |e| format!(", seed error {e:+.1}°"));
        parts.push(format!("caught{found} ({:.0} rpm true){err}", c.speed_rpm));
    }
    match s.convergence_time {
        // Inside the band at the first closed-loop sample already.
        Some(t) if t < 2.0 * trace.sample_time => parts.push("inside the ±2° band from the seed on".into()),
        Some(t) => parts.push(format!("inside the ±2° band {:.0} ms after the last seed", t * 1e3)),
        None => parts.push("outside the ±2° band at the end".into()),
    }
    if let (Some(m), Some(sd)) = (s.angle_error_mean_deg, s.angle_error_std_deg) {
        parts.push(format!("steady angle error {m:+.2}° ± {sd:.2}°"));
    }
    if let Some(e) = s.speed_error_rms_rpm {
        parts.push(format!("speed error {e:.1} rpm rms"));
    }
    parts.join("; ")
}

/// One figure of the page.
#[derive(Serialize)]
struct FigureJson {
    scenario: String,
    file: String,
    outcome: &'static str,
}

/// What `gallery` prints.
#[derive(Serialize)]
pub(crate) struct GalleryJson {
    program: &'static str,
    version: &'static str,
    page: String,
    figures: Vec<FigureJson>,
    detection: String,
    /// Detections of the sweep that found no angle.
    detection_failed: usize,
}

/// The page and its figures' directory for `--out`.
fn paths(out: &Path) -> Result<(PathBuf, PathBuf), String> {
    let shown = out.display();
    if out.extension().is_none_or(|e| e != "md") {
        return Err(format!("--out {shown}: must name a Markdown file (.md)"));
    }
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(format!("--out {shown}: {} is not a directory", dir.display()));
    }
    if out.is_dir() {
        return Err(format!("--out {shown}: is a directory"));
    }
    Ok((out.to_path_buf(), dir.join("figures")))
}

/// Runs every preset and the sweep, writes the figures into `figures/` beside `out` (replaced whole)
/// and the page `out`, and returns the summary to print.
pub(crate) fn gallery(config: Option<&PathBuf>, out: &Path) -> Result<GalleryJson, String> {
    let (page_path, figures_dir) = paths(out)?;
    let names = files();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    // Before any work, so that a bad --out costs nothing.
    let staging = Staging::new(&figures_dir, &name_refs)?;
    let mut page = String::from(
        "# Gallery\n\n\
         Every scenario preset of `sensorless run` on the built-in motor and drive (the paper's Table III \
         motor, 20 mA rms sensor noise, 12-bit ADC, switching inverter, saturating plant), as the figure \
         that `run` writes shows it, and the detector sweep. This page and its figures are written by one \
         command, run at the workspace root:\n\n\
         ```sh\ncargo run --release -p sensorless-cli -- gallery\n```\n\n\
         Edit the program (`crates/sensorless-cli/src/gallery.rs`), not this page.\n\n\
         ## Reading a run's figure\n\n\
         - **The strip at the top** is the drive's phase over time (catch: the motion check; detect: the \
         pulse test; commission; seed; run; fault) with the events labelled: faults (red, dashed), \
         restarts (orange, dashed), detections (green) and motion checks (purple). The same lines cross \
         every panel below.\n\
         - **Speed**: reference (black, dashed), true and estimated. **Angle error**, estimated − true, from \
         the seed on, with the ±2° band inside which the estimate counts as converged.\n\
         - **Currents** id and iq in the estimated rotor frame: measured (wide) and reference (thin, \
         dashed, drawn over them, so each shows through the other).\n\
         - **Voltage**: the commanded vd, vq and |v| against the controller's voltage limit; the right \
         axis reads the same lines as a modulation index (1 = the linear limit Vdc/√3).\n\
         - **NIS** (logarithmic): per sample, its mean over the drive's divergence window, the 95 % bounds \
         of that mean for a consistent filter, and the divergence limit that faults the drive.\n\
         - **Torque**: the plant's electromagnetic torque and the load.\n\
         - **The close-up** at the bottom is the first motion check and pulse test, pulse by pulse in \
         the order applied: the shorts (labelled with their duration), the short pulses and the long \
         pulses (labelled with their switch state C1 C2 C3), each part on its own current scale, with \
         three bars per pulse: the phase currents ia, ib, ic read at its end.\n\n",
    );
    let mut figures = Vec::new();
    for &preset in Preset::value_variants() {
        let v = crate::load(config, |c, origins| {
            c.scenario.preset = preset;
            origins.set_by_flag("scenario.preset", "gallery");
        })?;
        let trace =
            sensorless_sim::run(&v.drive, &v.scenario).map_err(|e| format!("{}: {e}", preset.name()))?;
        let file = figure_file(preset);
        staging.write_bytes(&file, &png(&run::figure(&v, &trace))?)?;
        let outcome = Outcome::of(&trace.summary);
        let name = preset.name();
        let _ = write!(
            page,
            "## {name}\n\n{}.\n\n![The figure of `sensorless run --scenario {name}`](figures/{file})\n\n{}\n\n\
             In this run: {}.\n\n",
            preset.description(),
            what_to_see(preset),
            facts(&trace)
        );
        figures.push(FigureJson { scenario: name, file, outcome: outcome.name() });
        eprintln!("gallery: {}", preset.name());
    }
    let v = crate::load(config, |_, _| {})?;
    let args = sweep_args();
    detect::plan(&v, &args)?;
    let rows = detect::sweep(&v, &args)?;
    staging.write_bytes(DETECTION_FIGURE, &png(&detect::figure(&args, &rows))?)?;
    let failed = rows.iter().filter(|r| r.is_none()).count();
    let _ = write!(
        page,
        "## The detector sweep\n\n\
         `sensorless detect --step-deg 2 --trials 5`: the pulse test on the locked rotor at every 2° of \
         electrical angle, five trials each, at 0, 20 and 50 mA rms of current noise.\n\n\
         ![The figure of `sensorless detect --step-deg 2 --trials 5`](figures/{DETECTION_FIGURE})\n\n\
         The worst error over the trials against the rotor angle, on a linear axis and as a polar plot. \
         Without noise the closed form is exact up to the saturation's small distortion; with noise the \
         error grows evenly around the turn, with no angle where the method fails. {failed} of {} \
         detections found no angle.\n",
        rows.len()
    );
    // The page goes in only after its figures: a failure before leaves the previous page and figures.
    let tmp = page_path.with_extension(format!("md.partial-{}", std::process::id()));
    std::fs::write(&tmp, &page).map_err(|e| format!("cannot write {}: {e}", tmp.display()))?;
    if let Err(e) = staging.commit() {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, &page_path).map_err(|e| format!("cannot write {}: {e}", page_path.display()))?;
    eprintln!("wrote {} and {} figures into {}", page_path.display(), names.len(), figures_dir.display());
    Ok(GalleryJson {
        program: env!("CARGO_PKG_NAME"),
        version: env!("CARGO_PKG_VERSION"),
        page: page_path.display().to_string(),
        figures,
        detection: DETECTION_FIGURE.to_string(),
        detection_failed: failed,
    })
}
