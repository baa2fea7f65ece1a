//! PNG figures for the identification report (the paper's Fig. 3, 5, 7, 8 and the
//! steady-state map) and the closed-loop example (Fig. 11), drawn with plotters. Text
//! needs a TrueType font: DejaVu Sans from
//! the system (Debian's fonts-dejavu-core), or the file named by `THERMO_FONT`.

use std::path::Path;

use plotters::prelude::*;

type PlotResult = Result<(), String>;

const FONT_CANDIDATES: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers the font once; an error names where it looked.
pub fn register_font() -> PlotResult {
    let candidates: Vec<String> = std::env::var("THERMO_FONT")
        .into_iter()
        .chain(FONT_CANDIDATES.map(String::from))
        .collect();
    let path = candidates.iter().find(|p| Path::new(p).exists()).ok_or_else(|| {
        format!("no TrueType font for the plots: looked for {} (set THERMO_FONT, or apt-get install fonts-dejavu-core)", candidates.join(", "))
    })?;
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        Box::leak(bytes.into_boxed_slice()),
    )
    .map_err(|_| format!("{path} is not a usable TrueType font"))
}

fn failed(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Named curves over a shared x axis in one panel.
pub struct Panel<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub curves: Vec<(&'a str, &'a [f64])>,
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (low, high) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    let pad = ((high - low) * 0.05).max(1e-9);
    (low - pad, high + pad)
}

/// Panels stacked vertically, all against `x` (time in s, or an input in V).
pub fn stacked(path: &Path, x: &[f64], x_label: &str, panels: &[Panel]) -> PlotResult {
    let root = BitMapBackend::new(path, (1000, 280 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(failed)?;
    let (x_low, x_high) = bounds(x.iter().copied());
    for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let (y_low, y_high) = bounds(panel.curves.iter().flat_map(|(_, ys)| ys.iter().copied()));
        let mut chart = ChartBuilder::on(area)
            .caption(panel.title, ("sans-serif", 20))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(x_low..x_high, y_low..y_high)
            .map_err(failed)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label)
            .draw()
            .map_err(failed)?;
        for ((name, ys), colour) in panel.curves.iter().zip(COLOURS.iter().cycle()) {
            chart
                .draw_series(LineSeries::new(
                    x.iter().copied().zip(ys.iter().copied()),
                    colour,
                ))
                .map_err(failed)?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
        }
        if panel.curves.len() > 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(failed)?;
        }
    }
    root.present().map_err(failed)
}

/// A heat map of `value(i, j)` over `xs[i]`, `ys[j]` in each of several panels side by side,
/// coloured from blue (the panel's lowest) to red (its highest); `log` colours by log10.
pub fn heat_maps(
    path: &Path,
    titles: &[String],
    axes: (&str, &str),
    xs: &[f64],
    ys: &[f64],
    value: &dyn Fn(usize, usize, usize) -> f64,
    log: bool,
) -> PlotResult {
    let root = BitMapBackend::new(path, (460 * titles.len() as u32, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(failed)?;
    let step = |v: &[f64]| if v.len() > 1 { v[1] - v[0] } else { 1.0 };
    let (dx, dy) = (step(xs), step(ys));
    for (panel, (area, title)) in root
        .split_evenly((1, titles.len()))
        .iter()
        .zip(titles)
        .enumerate()
    {
        let transform = |v: f64| if log { v.log10() } else { v };
        let finite: Vec<f64> = (0..xs.len())
            .flat_map(|i| (0..ys.len()).map(move |j| (i, j)))
            .map(|(i, j)| transform(value(panel, i, j)))
            .filter(|v| v.is_finite())
            .collect();
        let (low, high) = bounds(finite.into_iter());
        let caption = format!("{title} ({low:.3} blue to {high:.3} red)");
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(
                xs[0] - dx / 2.0..xs[xs.len() - 1] + dx / 2.0,
                ys[0] - dy / 2.0..ys[ys.len() - 1] + dy / 2.0,
            )
            .map_err(failed)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(axes.0)
            .y_desc(axes.1)
            .draw()
            .map_err(failed)?;
        let cells = (0..xs.len())
            .flat_map(|i| (0..ys.len()).map(move |j| (i, j)))
            .map(|(i, j)| {
                let v = transform(value(panel, i, j));
                let t = if v.is_finite() {
                    ((v - low) / (high - low)).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let colour = RGBColor(
                    (255.0 * t) as u8,
                    (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                    (255.0 * (1.0 - t)) as u8,
                );
                Rectangle::new(
                    [
                        (xs[i] - dx / 2.0, ys[j] - dy / 2.0),
                        (xs[i] + dx / 2.0, ys[j] + dy / 2.0),
                    ],
                    colour.filled(),
                )
            });
        chart.draw_series(cells).map_err(failed)?;
    }
    root.present().map_err(failed)
}
