//! The report's PNG figures, drawn with plotters: line charts (the robustness sweeps and the
//! attention weights), scatter plots on a logarithmic axis (accuracy against parameters and
//! against latency) and a confusion-matrix heat map.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/`, with its licence), so a
//! figure looks the same on a machine without fonts or a font library.

use std::error::Error;
use std::ops::Range;
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

const FONT: &str = "sans-serif";
const WIDTH: u32 = 1200;
const HEIGHT: u32 = 800;
/// Line and marker colours, told apart in print and by most colour-blind readers (Okabe-Ito).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

type PlotResult = Result<(), Box<dyn Error>>;

fn register_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        )
        .unwrap_or_else(|_| unreachable!("the embedded font is a valid TrueType file"));
    });
}

/// Draws onto a white canvas at `path`, naming the file in any error.
fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> PlotResult,
) -> PlotResult {
    register_font();
    let result = (|| {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })();
    result.map_err(|e: Box<dyn Error>| format!("cannot draw {}: {e}", path.display()).into())
}

/// One line of a chart: its legend entry and its points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// A line chart with markers at the measured points.
#[derive(Debug, Clone, PartialEq)]
pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub y_range: Range<f64>,
    pub series: Vec<Series>,
}

impl LineChart {
    fn x_range(&self) -> Range<f64> {
        let xs = || self.series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
        let low = xs().fold(f64::INFINITY, f64::min);
        let high = xs().fold(f64::NEG_INFINITY, f64::max);
        if low.is_finite() && high > low {
            low..high
        } else {
            let x = if low.is_finite() { low } else { 0.0 };
            x - 1.0..x + 1.0
        }
    }

    fn draw_on(&self, area: &DrawingArea<BitMapBackend<'_>, Shift>) -> PlotResult {
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, (FONT, 26))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(self.x_range(), self.y_range.clone())?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 16))
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()?;
        for (i, series) in self.series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(series.points.clone(), colour.stroke_width(3)))?
                .label(&series.name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3)));
            chart.draw_series(series.points.iter().map(|&p| Circle::new(p, 5, colour.filled())))?;
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 18))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
        Ok(())
    }
}

pub fn line_chart(path: &Path, chart: &LineChart) -> PlotResult {
    draw_png(path, (WIDTH, HEIGHT), |root| chart.draw_on(root))
}

/// Charts side by side under one title.
pub fn line_charts(path: &Path, title: &str, charts: &[LineChart]) -> PlotResult {
    let width = WIDTH * 3 / 4 * charts.len().max(1) as u32;
    draw_png(path, (width, HEIGHT), |root| {
        let root = root.titled(title, (FONT, 30))?;
        for (chart, area) in charts.iter().zip(root.split_evenly((1, charts.len().max(1)))) {
            chart.draw_on(&area)?;
        }
        Ok(())
    })
}

/// A labelled point of a scatter plot; points of one group share a colour and a legend entry.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledPoint {
    pub label: String,
    pub group: String,
    pub x: f64,
    pub y: f64,
}

/// A scatter plot with a logarithmic x axis, each point labelled.
pub fn log_x_scatter(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    points: &[LabelledPoint],
) -> PlotResult {
    let positive = || points.iter().map(|p| p.x).filter(|x| *x > 0.0);
    let low = positive().fold(f64::INFINITY, f64::min);
    let high = positive().fold(f64::NEG_INFINITY, f64::max);
    if !low.is_finite() {
        return Err(format!("{title}: no point with a positive x to draw on a log axis").into());
    }
    // Room on the right for the last point's label.
    let x_range = (low / 2.0..high * 4.0).log_scale();
    let y_low = points.iter().map(|p| p.y).fold(100.0, f64::min);
    let y_range = (y_low - 10.0).clamp(0.0, 90.0).floor()..100.0;
    let mut groups: Vec<&str> = Vec::new();
    for p in points {
        if !groups.contains(&p.group.as_str()) {
            groups.push(&p.group);
        }
    }
    draw_png(path, (WIDTH, HEIGHT), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 26))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(x_range, y_range)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 16))
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()?;
        for (i, group) in groups.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let members: Vec<&LabelledPoint> =
                points.iter().filter(|p| p.group == *group && p.x > 0.0).collect();
            chart
                .draw_series(
                    members
                        .iter()
                        .map(|p| Circle::new((p.x, p.y), 7, colour.filled())),
                )?
                .label(*group)
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, colour.filled()));
            chart.draw_series(
                members
                    .iter()
                    .map(|p| Text::new(p.label.clone(), (p.x, p.y), (FONT, 15).into_font().color(&BLACK))),
            )?;
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 18))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
        Ok(())
    })
}

/// A confusion matrix (rows: true class) as a heat map of each row's shares, with the counts
/// written in the cells.
pub fn confusion_heat_map(
    path: &Path,
    title: &str,
    classes: &[String],
    confusion: &[Vec<u64>],
) -> PlotResult {
    let n = classes.len();
    if n == 0 || confusion.len() != n || confusion.iter().any(|row| row.len() != n) {
        return Err(format!("{title}: a {n}-class confusion matrix must be {n} x {n}").into());
    }
    // plotters' integer ranges include their end: 0..n - 1 is n segments, one per class.
    let axis = || (0..n - 1).into_segmented();
    draw_png(path, (1400, 1000), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 26))
            .margin(20)
            .x_label_area_size(70)
            .y_label_area_size(170)
            .build_cartesian_2d(axis(), axis())?;
        // Row 0 at the top, as a matrix is read.
        let name = |v: &SegmentValue<usize>, flip: bool| match v {
            SegmentValue::CenterOf(i) if *i < n => classes[if flip { n - 1 - i } else { *i }].clone(),
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("predicted class")
            .y_desc("true class")
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 15))
            .x_labels(n)
            .y_labels(n)
            .x_label_formatter(&|v| name(v, false))
            .y_label_formatter(&|v| name(v, true))
            .draw()?;
        for (t, row) in confusion.iter().enumerate() {
            let total = row.iter().sum::<u64>().max(1) as f64;
            let y = n - 1 - t;
            for (x, &count) in row.iter().enumerate() {
                let share = count as f64 / total;
                let shade = |full: f64| (255.0 - share * full) as u8;
                let fill = RGBColor(shade(255.0), shade(140.0), shade(45.0));
                let corner = |x, y| (SegmentValue::Exact(x), SegmentValue::Exact(y));
                chart.draw_series(std::iter::once(Rectangle::new(
                    [corner(x, y), corner(x + 1, y + 1)],
                    fill.filled(),
                )))?;
                let ink = if share > 0.55 { WHITE } else { BLACK };
                let centred = Pos::new(HPos::Center, VPos::Center);
                chart.draw_series(std::iter::once(Text::new(
                    count.to_string(),
                    (SegmentValue::CenterOf(x), SegmentValue::CenterOf(y)),
                    (FONT, 18).into_font().color(&ink).pos(centred),
                )))?;
            }
        }
        Ok(())
    })
}

/// Tick labels without needless decimals: 10000, 0.5, 0.05.
fn tick(v: &f64) -> String {
    let s = format!("{:.3}", v);
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut pixels).unwrap();
        (info.width, info.height, pixels)
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("terrain-plot-{}-{name}.png", std::process::id()))
    }

    /// Pixels that are not white: the figure has content, not just a canvas.
    fn inked(pixels: &[u8]) -> usize {
        pixels.chunks(3).filter(|p| p.iter().any(|&v| v < 200)).count()
    }

    #[test]
    fn every_figure_kind_is_a_png_with_content() {
        let line = scratch("line");
        let chart = LineChart {
            title: "Accuracy under load".into(),
            x_label: "load (training standard deviations)".into(),
            y_label: "Acc (%)".into(),
            y_range: 0.0..100.0,
            series: vec![Series {
                name: "with MAL".into(),
                points: vec![(0.0, 70.0), (1.0, 50.0), (2.0, 20.0)],
            }],
        };
        line_chart(&line, &chart).unwrap();
        let panels = scratch("panels");
        line_charts(&panels, "Two panels", &[chart.clone(), chart]).unwrap();
        let scatter = scratch("scatter");
        let points = [
            LabelledPoint {
                label: "a".into(),
                group: "g".into(),
                x: 10.0,
                y: 50.0,
            },
            LabelledPoint {
                label: "b".into(),
                group: "h".into(),
                x: 1e5,
                y: 80.0,
            },
        ];
        log_x_scatter(&scatter, "Acc against size", "parameters", "Acc (%)", &points).unwrap();
        let heat = scratch("heat");
        let classes = vec!["sand".to_owned(), "tiles".to_owned()];
        confusion_heat_map(&heat, "Confusion", &classes, &[vec![5, 1], vec![0, 6]]).unwrap();
        for (path, width) in [
            (&line, WIDTH),
            (&panels, 2 * WIDTH * 3 / 4),
            (&scatter, WIDTH),
            (&heat, 1400),
        ] {
            let (w, _, pixels) = decode(path);
            assert_eq!(w, width, "{}", path.display());
            assert!(inked(&pixels) > 5_000, "{} is nearly blank", path.display());
            std::fs::remove_file(path).unwrap();
        }
    }

    #[test]
    fn malformed_inputs_are_refused_by_name() {
        let path = scratch("bad");
        let err = confusion_heat_map(&path, "Confusion", &["a".into()], &[vec![1, 2]]).unwrap_err();
        assert!(err.to_string().contains("1 x 1"), "{err}");
        let point = LabelledPoint {
            label: "a".into(),
            group: "g".into(),
            x: 0.0,
            y: 1.0,
        };
        let err = log_x_scatter(&path, "Sizes", "x", "y", &[point]).unwrap_err();
        assert!(err.to_string().contains("positive"), "{err}");
    }
}
