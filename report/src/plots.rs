//! The report's figures, as PNG: the top-down trajectory with debris, LiDAR rays and the fault
//! marker (the paper's Fig. 1) and the per-channel anomaly heatmap with the injection lines and
//! the sub-policy timeline (Fig. 4), each of the first episode of every method that flew.

use std::path::{Path, PathBuf};

use fsw::icd::{Channel, NUM_CHANNELS};
use fsw::Mode;
use plotters::prelude::*;

use sim_harness::sil::campaign::CampaignResult;
use sim_harness::sil::error::SilError;
use sim_harness::sil::executive::EpisodeResult;
use stack::Method;

/// Figure size, pixels.
const SIZE: (u32, u32) = (1000, 900);
/// LiDAR rays drawn at most (the sweep is subsampled evenly).
const MAX_RAYS: usize = 400;

/// The error of a figure that could not be drawn at `path`.
pub(crate) fn plot_err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> SilError + '_ {
    move |e| SilError::Plot {
        path: path.display().to_string(),
        reason: format!("{e:?}"),
    }
}

/// The colour of a mode in both figures.
pub fn mode_colour(m: Mode) -> RGBColor {
    match m {
        Mode::Boot => RGBColor(150, 150, 150),
        Mode::Nominal => RGBColor(40, 160, 60),
        Mode::SafeHold => RGBColor(240, 140, 0),
        Mode::MpcFallback => RGBColor(40, 90, 220),
        Mode::Passive => RGBColor(0, 0, 0),
    }
}

/// Writes the figures of the first episode of each method that flew.
pub fn write_figures(result: &CampaignResult, out: &Path) -> Result<Vec<PathBuf>, SilError> {
    let mut files = Vec::new();
    for m in &result.methods {
        let Ok(run) = &m.status else { continue };
        let Some(ep) = run.episodes.first() else {
            continue;
        };
        let p = out.join(format!("trajectory_{}.png", m.method.name()));
        trajectory(ep, &p)?;
        files.push(p);
        let p = out.join(format!("anomaly_heatmap_{}.png", m.method.name()));
        heatmap(
            ep,
            result.config.sil.env.dt_s,
            &channel_tau(result, m.method),
            &p,
        )?;
        files.push(p);
    }
    Ok(files)
}

/// Fig. 1: the x–y projection of the flight.
pub fn trajectory(ep: &EpisodeResult, path: &Path) -> Result<(), SilError> {
    let err = plot_err(path);
    let (s, g) = (ep.reset.start_m, ep.reset.goal_m);
    let mut xs = vec![s[0], g[0]];
    let mut ys = vec![s[1], g[1]];
    for r in &ep.rows {
        xs.push(r.position_m[0]);
        ys.push(r.position_m[1]);
    }
    let fmin = |v: &[f32]| v.iter().copied().fold(f32::INFINITY, f32::min);
    let fmax = |v: &[f32]| v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    // Square window around the flight, 15 m of margin, so circles stay round.
    let (cx, cy) = (0.5 * (fmin(&xs) + fmax(&xs)), 0.5 * (fmin(&ys) + fmax(&ys)));
    let half = 0.5 * (fmax(&xs) - fmin(&xs)).max(fmax(&ys) - fmin(&ys)) + 15.0;
    let (x0, x1, y0, y1) = (cx - half, cx + half, cy - half, cy + half);

    let root = BitMapBackend::new(path, (SIZE.1, SIZE.1)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let title = format!(
        "{} seed {}: {} ({})",
        ep.method.name(),
        ep.seed,
        ep.outcome.name(),
        ep.reset
            .faults
            .first()
            .map_or("no fault".to_string(), |f| format!(
                "{} at {:.1} s",
                f.kind.name(),
                f.onset_s
            ))
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .light_line_style(WHITE)
        .draw()
        .map_err(&err)?;

    if let Some(fig) = &ep.figures {
        let grey = RGBColor(120, 120, 120);
        chart
            .draw_series(
                fig.debris
                    .iter()
                    .filter(|d| {
                        let p = d.position_m;
                        p[0] > x0 - d.radius_m
                            && p[0] < x1 + d.radius_m
                            && p[1] > y0 - d.radius_m
                            && p[1] < y1 + d.radius_m
                    })
                    .map(|d| {
                        let pts: Vec<(f32, f32)> = (0..24)
                            .map(|i| {
                                let a = i as f32 * std::f32::consts::TAU / 24.0;
                                (
                                    d.position_m[0] + d.radius_m * a.cos(),
                                    d.position_m[1] + d.radius_m * a.sin(),
                                )
                            })
                            .collect();
                        Polygon::new(pts, grey.mix(0.6).filled())
                    }),
            )
            .map_err(&err)?
            .label("debris (bounding circle)")
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, grey.filled()));
        if let Some((v, pts)) = &fig.sweep {
            let step = (pts.len() / MAX_RAYS).max(1);
            let red = RGBColor(220, 30, 30);
            chart
                .draw_series(
                    pts.iter()
                        .step_by(step)
                        .map(|p| PathElement::new(vec![(v[0], v[1]), (p[0], p[1])], red.mix(0.25))),
                )
                .map_err(&err)?
                .label("LiDAR rays (returns)")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red));
        }
    }
    // The flight, coloured by the mode that flew each cycle.
    for w in ep.rows.windows(2) {
        let c = mode_colour(w[1].mode);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![
                    (w[0].position_m[0], w[0].position_m[1]),
                    (w[1].position_m[0], w[1].position_m[1]),
                ],
                c.stroke_width(2),
            )))
            .map_err(&err)?;
    }
    for m in [Mode::Nominal, Mode::SafeHold, Mode::MpcFallback] {
        let c = mode_colour(m);
        chart
            .draw_series(std::iter::empty::<PathElement<(f32, f32)>>())
            .map_err(&err)?
            .label(format!("flight: {}", m.name()))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .draw_series([
            TriangleMarker::new((s[0], s[1]), 8, BLACK.filled()),
            TriangleMarker::new((g[0], g[1]), 8, RGBColor(40, 160, 60).filled()),
        ])
        .map_err(&err)?;
    if let Some(f) = ep.reset.faults.first() {
        if let Some(r) = ep.rows.iter().find(|r| r.t_s >= f.onset_s) {
            let p = r.position_m;
            chart
                .draw_series(std::iter::once(Cross::new(
                    (p[0], p[1]),
                    10,
                    RGBColor(200, 0, 200).stroke_width(3),
                )))
                .map_err(&err)?
                .label(format!("fault onset ({})", f.kind.name()))
                .legend(|(x, y)| Cross::new((x + 10, y), 5, RGBColor(200, 0, 200).stroke_width(2)));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(&err)?;
    root.present().map_err(&err)
}

/// White → red by score / τ (saturating at 2τ).
fn heat(score: f32, tau: f32) -> RGBColor {
    let x = if tau > 0.0 && score.is_finite() {
        (score / tau / 2.0).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let c = |w: f32, r: f32| (w + (r - w) * x) as u8;
    RGBColor(c(255.0, 200.0), c(255.0, 0.0), c(255.0, 0.0))
}

/// Each channel's own τ for `method` in `result`'s campaign: its calibration file's, else the
/// core's configured latch's (the frame-health monitor's unit thresholds).
pub fn channel_tau(result: &CampaignResult, method: Method) -> [f32; NUM_CHANNELS] {
    let cfg = &result.config;
    let path = method.calibration_path(&cfg.weights_dir);
    match stack::calibration::DetectorCalibration::load(&path) {
        Ok(c) if method.needs_weights() => c.channel_tau,
        _ => *cfg.sil.stack.core.latch.channel_tau(),
    }
}

/// Fig. 4: per-channel scores over time (rows), each against its own τ, the overall score
/// against τ_fault, the mode timeline, and lines at the fault's onset and clear; a colour bar and
/// a legend on the right.
pub fn heatmap(
    ep: &EpisodeResult,
    dt: f32,
    channel_tau: &[f32; NUM_CHANNELS],
    path: &Path,
) -> Result<(), SilError> {
    let err = plot_err(path);
    let t_end = ep.rows.last().map_or(1.0, |r| r.t_s + dt).max(dt);
    let root = BitMapBackend::new(path, (SIZE.0 + 200, 440)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let (main, side) = root.split_horizontally(SIZE.0);
    let mut chart = ChartBuilder::on(&main)
        .caption(
            format!(
                "{} seed {}: anomaly score / own tau per channel, and mode",
                ep.method.name(),
                ep.seed
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(90)
        .build_cartesian_2d(0f32..t_end, 0f32..(NUM_CHANNELS as f32 + 2.0))
        .map_err(&err)?;
    let labels: Vec<String> = std::iter::once("mode".to_string())
        .chain(Channel::ALL.iter().map(|c| c.name().to_string()))
        .chain(std::iter::once("overall".to_string()))
        .collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .disable_x_mesh()
        .y_labels(labels.len() * 2 + 1)
        .y_label_formatter(&|y: &f32| {
            let f = y.fract();
            if (f - 0.5).abs() < 0.01 {
                labels.get(*y as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc("time [s]")
        .draw()
        .map_err(&err)?;
    let cells = ep.rows.iter().flat_map(|r| {
        let t = r.t_s;
        let mut v = vec![Rectangle::new(
            [(t, 0.0), (t + dt, 1.0)],
            mode_colour(r.mode).filled(),
        )];
        for (c, (&score, &tau)) in r.channel_scores.iter().zip(channel_tau).enumerate() {
            let y = 1.0 + c as f32;
            v.push(Rectangle::new(
                [(t, y), (t + dt, y + 1.0)],
                heat(score, tau).filled(),
            ));
        }
        let y = 1.0 + NUM_CHANNELS as f32;
        v.push(Rectangle::new(
            [(t, y), (t + dt, y + 1.0)],
            heat(r.score, r.tau).filled(),
        ));
        v
    });
    chart.draw_series(cells).map_err(&err)?;
    let top = NUM_CHANNELS as f32 + 2.0;
    // Every scheduled event: its onset (black) and, if transient, its clear (grey).
    for f in &ep.reset.faults {
        let mut lines = vec![(f.onset_s, BLACK)];
        if let Some(c) = f.clear_s() {
            lines.push((c, CLEAR_LINE));
        }
        for (t, c) in lines {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(t, 0.0), (t, top)],
                    c.stroke_width(2),
                )))
                .map_err(&err)?;
        }
    }
    // Sub-policy activations (the paper's green triangles): each switch into SafeHold or
    // MpcFallback, on the mode row.
    let activations = ep.rows.windows(2).filter_map(|w| {
        let switched =
            w[1].mode != w[0].mode && matches!(w[1].mode, Mode::SafeHold | Mode::MpcFallback);
        switched.then(|| TriangleMarker::new((w[1].t_s, 0.5), 7, ACTIVATION.filled()))
    });
    chart.draw_series(activations).map_err(&err)?;
    heatmap_key(&side).map_err(&err)?;
    root.present().map_err(&err)
}

/// Colour of a fault's clear line.
const CLEAR_LINE: RGBColor = RGBColor(90, 90, 90);
/// Colour of a sub-policy activation marker.
const ACTIVATION: RGBColor = RGBColor(0, 150, 0);

/// The heatmap's colour bar (score / τ from 0 to 2) and its legend of modes and markers.
fn heatmap_key<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", 14).into_font();
    area.draw(&Text::new("score / tau", (10, 30), font.clone()))?;
    let (x0, y0, h) = (14, 50, 120);
    for k in 0..h {
        // Top = 2τ (red), bottom = 0 (white).
        let x = 2.0 * (h - k) as f32 / h as f32;
        area.draw(&Rectangle::new(
            [(x0, y0 + k), (x0 + 22, y0 + k + 1)],
            heat(x, 1.0).filled(),
        ))?;
    }
    area.draw(&Rectangle::new([(x0, y0), (x0 + 22, y0 + h)], BLACK))?;
    for (label, frac) in [(">= 2", 0.0), ("1 (tau)", 0.5), ("0", 1.0)] {
        let y = y0 + (frac * h as f64) as i32;
        area.draw(&Text::new(label, (x0 + 30, y - 6), font.clone()))?;
    }
    let mut y = y0 + h + 24;
    for m in [
        Mode::Boot,
        Mode::Nominal,
        Mode::SafeHold,
        Mode::MpcFallback,
        Mode::Passive,
    ] {
        area.draw(&Rectangle::new(
            [(x0, y), (x0 + 16, y + 12)],
            mode_colour(m).filled(),
        ))?;
        area.draw(&Text::new(format!("{m:?}"), (x0 + 24, y - 1), font.clone()))?;
        y += 18;
    }
    area.draw(&PathElement::new(
        vec![(x0, y + 6), (x0 + 16, y + 6)],
        BLACK.stroke_width(2),
    ))?;
    area.draw(&Text::new("fault onset", (x0 + 24, y - 1), font.clone()))?;
    y += 18;
    area.draw(&PathElement::new(
        vec![(x0, y + 6), (x0 + 16, y + 6)],
        CLEAR_LINE.stroke_width(2),
    ))?;
    area.draw(&Text::new("fault clear", (x0 + 24, y - 1), font.clone()))?;
    y += 18;
    area.draw(&TriangleMarker::new(
        (x0 + 8, y + 6),
        6,
        ACTIVATION.filled(),
    ))?;
    area.draw(&Text::new("sub-policy on", (x0 + 24, y - 1), font))?;
    Ok(())
}

/// One channel's ROC for [`roc`]: its name, the sweep as (false-alarm, detection) shares, and the
/// calibrated operating point.
pub struct RocCurve<'a> {
    /// Channel name.
    pub name: &'a str,
    /// (false-alarm rate, detection rate) per threshold.
    pub points: Vec<(f64, f64)>,
    /// The point at the calibrated τ.
    pub chosen: (f64, f64),
}

/// The detector calibration's ROC: per-cycle detection against false-alarm rate per channel
/// (false-alarm axis logarithmic from 10⁻⁵), the calibrated τ marked on each curve.
pub fn roc(curves: &[RocCurve<'_>], title: &str, path: &Path) -> Result<(), SilError> {
    let err = plot_err(path);
    let floor = 1e-5f64;
    let root = BitMapBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d((floor..1.0f64).log_scale(), 0f64..1.0f64)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc("false-alarm rate (share of nominal cycles above tau; 0 drawn at 1e-5)")
        .y_desc("detection rate (share of faulted cycles above tau)")
        .draw()
        .map_err(&err)?;
    let palette = [
        RGBColor(200, 30, 30),
        RGBColor(30, 110, 200),
        RGBColor(20, 150, 60),
        RGBColor(140, 60, 170),
    ];
    for (i, c) in curves.iter().enumerate() {
        let colour = palette[i % palette.len()];
        let pts: Vec<(f64, f64)> = c.points.iter().map(|&(f, d)| (f.max(floor), d)).collect();
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(&err)?
            .label(c.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(std::iter::once(Circle::new(
                (c.chosen.0.max(floor), c.chosen.1),
                6,
                colour.filled(),
            )))
            .map_err(&err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(&err)?;
    root.present().map_err(&err)
}
