//! The figures as a reader gets them: every figure of one run and of one sweep is a PNG of the expected
//! dimensions whose pixels hold the drawing (not a blank or a clipped image) and an SVG of the same
//! layout; the committed gallery (`docs/gallery.md`, `docs/figures/`) shows every figure that the
//! `gallery` command writes, and nothing else.

use std::path::Path;

mod common;

use common::{scratch, sensorless};

/// What a PNG file holds.
struct Png {
    bytes: usize,
    width: u32,
    height: u32,
    /// Share of pixels that are not white.
    inked: f64,
    /// Whether the blue of the first line of every panel (true speed, id, ...) is drawn.
    has_blue: bool,
}

fn read_png(path: &Path) -> Png {
    let file = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let decoder = png::Decoder::new(std::io::Cursor::new(&file[..]));
    let mut reader = decoder.read_info().unwrap_or_else(|e| panic!("{} is not a PNG: {e}", path.display()));
    let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut pixels).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    let rgb: Vec<&[u8]> = pixels[..info.buffer_size()].chunks(3).collect();
    let inked = rgb.iter().filter(|p| p != &&[255, 255, 255]).count() as f64 / rgb.len() as f64;
    Png {
        bytes: file.len(),
        width: info.width,
        height: info.height,
        inked,
        has_blue: rgb.iter().any(|p| *p == [31, 119, 180]),
    }
}

/// The figure of a run: 1280 pixels wide, a title, the phase strip, six time panels of 190 pixels and
/// the close-up of 300; drawn lines, grids and text ink a few to a few tens of percent of it. A blank
/// image of that size encodes to under 10 kB, the drawn one to about 150 kB.
fn check_run_figure(p: &Png, what: &str) {
    assert_eq!((p.width, p.height), (1280, 40 + 84 + 6 * 190 + 300), "{what}");
    assert!((40_000..1_500_000).contains(&p.bytes), "{what}: {} bytes", p.bytes);
    assert!((0.03..0.6).contains(&p.inked), "{what}: {:.3} of the pixels inked", p.inked);
    assert!(p.has_blue, "{what}: no line drawn in the first colour");
}

#[test]
fn every_figure_of_a_run_and_a_sweep_is_a_plausible_png_and_svg() {
    let dir = scratch("run");
    let out = dir.join("run");
    let o = sensorless(&["run", "--scenario", "trip-restart", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let png = read_png(&out.join("figure.png"));
    check_run_figure(&png, "run figure");
    println!("run figure: {} bytes, {}x{}, {:.3} inked", png.bytes, png.width, png.height, png.inked);
    let svg = std::fs::read_to_string(out.join("figure.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains(r#"width="1280""#) && svg.contains(r#"height="1564""#), "{}", &svg[..200]);
    for caption in
        ["Speed", "Angle error", "Currents", "Commanded voltage", "Normalised innovation", "Torque"]
    {
        assert!(svg.contains(caption), "no panel `{caption}` in the SVG");
    }
    // The events of this run are marked: the trip, the restart, the detection and the catch.
    for label in ["overcurrent", "restart", "detected", "caught at"] {
        assert!(svg.contains(label), "no `{label}` marker in the SVG");
    }
    // And its close-up has every pulse: the 210 pulses of the test (32 short-pulse sets of six, three
    // long ones) with their switch states.
    assert!(svg.contains("210 pulses"), "no close-up of the pulse test");

    let out = dir.join("detect");
    let o = sensorless(&[
        "detect",
        "--step-deg",
        "15",
        "--trials",
        "1",
        "--noise-ma",
        "0,50",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let png = read_png(&out.join("detection_error.png"));
    println!("detection figure: {} bytes, {}x{}, {:.3} inked", png.bytes, png.width, png.height, png.inked);
    assert_eq!((png.width, png.height), (1280, 600));
    assert!((20_000..1_000_000).contains(&png.bytes), "{} bytes", png.bytes);
    assert!((0.02..0.5).contains(&png.inked) && png.has_blue, "{:.3} inked", png.inked);
    let svg = std::fs::read_to_string(out.join("detection_error.svg")).unwrap();
    assert!(svg.contains("Polar") && svg.contains("saturating 50 mA"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_gallery_shows_every_figure_its_command_writes() {
    let dir = scratch("gallery");
    let page = dir.join("gallery.md");
    let o = sensorless(&["gallery", "--out", page.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    let mut written: Vec<String> = std::fs::read_dir(dir.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    written.sort();
    let figures = summary["figures"].as_array().unwrap();
    assert_eq!(figures.len(), 17, "one figure per scenario preset");
    assert_eq!(written.len(), figures.len() + 1, "and the detector sweep's: {written:?}");
    for f in &written {
        let p = read_png(&dir.join("figures").join(f));
        if f != "detection.png" {
            check_run_figure(&p, f);
        }
    }

    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs");
    let committed_page = std::fs::read_to_string(docs.join("gallery.md")).unwrap();
    let mut committed: Vec<String> = std::fs::read_dir(docs.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    committed.sort();
    assert_eq!(committed, written, "docs/figures holds what `sensorless gallery` writes, nothing else");
    let generated = std::fs::read_to_string(&page).unwrap();
    for f in &written {
        let link = format!("](figures/{f})");
        assert!(committed_page.contains(&link), "docs/gallery.md does not show {f}");
        assert!(generated.contains(&link), "the generated page does not show {f}");
        let p = read_png(&docs.join("figures").join(f));
        assert!(
            p.width == 1280 && p.bytes > 20_000,
            "docs/figures/{f}: {}x{}, {} bytes",
            p.width,
            p.height,
            p.bytes
        );
    }
    // Every scenario has its section, its description and what to see in it.
    for f in figures {
        let name = f["scenario"].as_str().unwrap();
        let section = committed_page.split(&format!("\n## {name}\n")).nth(1).unwrap_or_default();
        let section = section.split("\n## ").next().unwrap_or_default();
        assert!(section.contains("In this run:"), "no section for {name} in docs/gallery.md");
        assert!(section.split("\n\n").filter(|p| p.len() > 60).count() >= 3, "{name}: {section}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
