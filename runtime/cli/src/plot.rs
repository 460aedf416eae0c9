//! Draws a report's figures as PNG and SVG with plotters, and writes its table.
//!
//! Text is rendered with the DejaVu Sans font bundled in `assets/` (so that reports look the
//! same on machines without fonts installed; its licence is next to it).

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::Context as _;
use plotters::coord::Shift;
use plotters::prelude::*;
use runtime_core::report::{Figure, Report, Style};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

const SIZE: (u32, u32) = (960, 600);

fn bounds(f: &Figure) -> ((f64, f64), (f64, f64)) {
    let pts = f
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |a: f64, b: f64| {
        let d = ((b - a) * 0.05).max(1e-9);
        (a - d, b + d)
    };
    let ((x0, x1), (y0, y1)) = (pad(x0, x1), pad(y0, y1));
    if f.equal_axes {
        let half = ((x1 - x0).max(y1 - y0)) / 2.0;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        return ((cx - half, cx + half), (cy - half, cy + half));
    }
    ((x0, x1), (y0, y1))
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, f: &Figure) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let ((x0, x1), (y0, y1)) = bounds(f);
    let mut chart = ChartBuilder::on(&root)
        .caption(&f.title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc(f.x_label.as_str())
        .y_desc(f.y_label.as_str())
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for (i, s) in f.series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        if f.style == Style::LinesAndPoints {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    if !f.series.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Writes every figure of `report` as `DIR/NAME.png` and `DIR/NAME.svg`, and the table as
/// `DIR/summary.md` and `DIR/summary.csv`; returns the files written.
pub fn write(report: &Report, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    register_font();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut files = Vec::new();
    for f in &report.figures {
        let png = dir.join(format!("{}.png", f.name));
        draw(BitMapBackend::new(&png, SIZE).into_drawing_area(), f)
            .with_context(|| format!("drawing {}", png.display()))?;
        let svg = dir.join(format!("{}.svg", f.name));
        draw(SVGBackend::new(&svg, SIZE).into_drawing_area(), f)
            .with_context(|| format!("drawing {}", svg.display()))?;
        files.extend([png, svg]);
    }
    let mut md = format!("# {}\n\n{}\n", report.title, report.table.markdown());
    for n in &report.notes {
        md += &format!("\n- {n}");
    }
    md += "\n\nFigures:\n";
    for f in &report.figures {
        md += &format!("\n- [{}]({}.svg) ([png]({}.png))", f.title, f.name, f.name);
    }
    md += "\n";
    let summary = dir.join("summary.md");
    std::fs::write(&summary, md).with_context(|| format!("writing {}", summary.display()))?;
    let csv = dir.join("summary.csv");
    std::fs::write(&csv, report.table.csv())
        .with_context(|| format!("writing {}", csv.display()))?;
    files.extend([summary, csv]);
    Ok(files)
}
