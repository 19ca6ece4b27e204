//! The charts every benchmark draws, in one style: one palette, one conversion of plotters'
//! errors ([`Drawn`]), an SVG page ([`page`]), the legend box ([`legend`]) and its keys
//! ([`line_key`], [`box_key`]), and the grouped bar chart several benchmarks share.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// The charts' colours, for every benchmark's chart.
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Plotters' results, as the benchmarks' errors (its error types borrow the backend's, which
/// `anyhow` cannot hold).
pub(crate) trait Drawn<T> {
    /// The value, or an error saying the chart could not be drawn and why.
    fn drawn(self) -> Result<T>;
}

impl<T, E: std::fmt::Display> Drawn<T> for std::result::Result<T, E> {
    fn drawn(self) -> Result<T> {
        self.map_err(|error| anyhow!("drawing a chart: {error}"))
    }
}

/// A white SVG page of `size` pixels at `path`.
pub(crate) fn page(path: &Path, size: (u32, u32)) -> Result<DrawingArea<SVGBackend<'_>, Shift>> {
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).drawn()?;
    Ok(root)
}

/// The legend box every chart uses, at `position`.
pub(crate) fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(position)
        .draw()
        .drawn()
}

/// A legend key for a line series of `colour`.
pub(crate) fn line_key(colour: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
}

/// A legend key for bars or filled marks of `colour`.
pub(crate) fn box_key(colour: RGBColor) -> impl Fn((i32, i32)) -> Rectangle<(i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
}

/// A series of a bar chart: its legend and its value for a row.
pub(crate) type Series<'a, R> = (&'a str, fn(&R) -> f64);

/// Bars grouped by row (one group per row, labelled with its name), one bar per series.
pub(crate) fn grouped_bars<R>(
    path: &Path,
    caption: &str,
    unit: &str,
    rows: &[R],
    name: fn(&R) -> String,
    series: &[Series<R>],
) -> Result<()> {
    let root = page(path, (760, 400))?;
    let top =
        rows.iter().flat_map(|r| series.iter().map(move |(_, f)| f(r))).fold(0.0, f64::max) * 1.3;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..rows.len() as f64, 0f64..top)
        .drawn()?;
    let names: Vec<String> = rows.iter().map(name).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(rows.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let index = x.floor() as usize;
            if (x - index as f64 - 0.5).abs() < 0.01 {
                names.get(index).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(unit)
        .draw()
        .drawn()?;
    let width = 0.8 / series.len() as f64;
    for (s, (label, value)) in series.iter().enumerate() {
        let colour = PALETTE[s % PALETTE.len()];
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                let x0 = i as f64 + 0.1 + s as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width * 0.9, value(r))], colour.filled())
            }))
            .drawn()?
            .label(*label)
            .legend(box_key(colour));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().drawn()
}
