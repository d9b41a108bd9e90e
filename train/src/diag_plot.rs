//! The PPO diagnostics figure: one panel per question the log answers (is the policy improving,
//! does the critic know anything, which loss drives the encoder, how far does the policy move,
//! how wide does it explore), all against timesteps.

use std::path::Path;

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::error::{io_err, Result, TrainError};
use super::ppo::probe::ProbeRow;
use super::ppo::trainer::LogRow;

/// A stretch of at most this many points also gets a marker per point (the probes).
const MARKED_POINTS: usize = 60;

/// One line of a panel: its name and (timesteps, value) points (non-finite ones are gaps).
type Series = (&'static str, Vec<(f64, f64)>);

/// Writes the six-panel diagnostics figure of one run's log (and its probe flights, if any).
pub fn plot_diagnostics(
    rows: &[LogRow],
    probes: &[ProbeRow],
    title: &str,
    path: &Path,
) -> Result<()> {
    let err = |e: &dyn std::fmt::Debug| TrainError::Io {
        path: path.display().to_string(),
        reason: format!("{e:?}"),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    // A long run has thousands of rows: each line is their moving median over a window of
    // 1/200 of the run, so a trend is visible through the per-update noise.
    let window = (rows.len() / 200).max(1);
    let col = |f: fn(&LogRow) -> f32| -> Vec<(f64, f64)> {
        let raw: Vec<f64> = rows.iter().map(|r| f64::from(f(r))).collect();
        rows.iter()
            .enumerate()
            .map(|(i, r)| (r.timesteps as f64, moving_median(&raw, i, window)))
            .collect()
    };
    let probe_share: Vec<(f64, f64)> = probes
        .iter()
        .map(|p| {
            (
                p.timesteps as f64,
                p.successes as f64 / p.episodes.max(1) as f64,
            )
        })
        .collect();
    let probe_collisions: Vec<(f64, f64)> = probes
        .iter()
        .map(|p| {
            (
                p.timesteps as f64,
                p.collisions as f64 / p.episodes.max(1) as f64,
            )
        })
        .collect();
    let panels: Vec<(&str, bool, Vec<Series>)> = vec![
        (
            "success: exploring rollouts (20 episodes) and deterministic probe",
            false,
            vec![
                ("rollouts", col(|r| r.success_rate_20)),
                ("probe", probe_share),
                ("probe collisions", probe_collisions),
            ],
        ),
        (
            "losses (log scale)",
            true,
            vec![
                ("value", col(|r| r.value_loss)),
                ("|policy|", col(|r| r.policy_loss.abs())),
                ("KL to start", col(|r| r.kl_to_start)),
            ],
        ),
        (
            "critic's explained variance",
            false,
            vec![(
                "explained variance",
                col(|r| r.explained_variance.max(-1.0)),
            )],
        ),
        (
            "gradient norm before clipping (log scale)",
            true,
            vec![
                ("encoder", col(|r| r.grad_encoder)),
                ("actor", col(|r| r.grad_actor)),
                ("critic", col(|r| r.grad_critic)),
                ("encoder, value part", col(|r| r.encoder_grad_value)),
                ("encoder, policy part", col(|r| r.encoder_grad_policy)),
            ],
        ),
        (
            "policy movement per update",
            false,
            vec![
                ("approx-KL ×10", col(|r| 10.0 * r.approx_kl)),
                ("clip fraction", col(|r| r.clip_fraction)),
            ],
        ),
        (
            "action σ (full scale 1)",
            false,
            vec![("mean σ", col(|r| r.action_std))],
        ),
    ];
    let root = BitMapBackend::new(path, (1500, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| err(&e))?;
    let t1 = rows
        .iter()
        .map(|r| r.timesteps)
        .chain(probes.iter().map(|p| p.timesteps))
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    for (area, (caption, log, series)) in root.split_evenly((2, 3)).iter().zip(panels) {
        draw_panel(area, caption, log, &series, t1).map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// The median of the finite values of `x[i + 1 − w ..= i]` (NaN when there are none).
fn moving_median(x: &[f64], i: usize, w: usize) -> f64 {
    let mut v: Vec<f64> = x[(i + 1).saturating_sub(w)..=i]
        .iter()
        .copied()
        .filter(|y| y.is_finite())
        .collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The y range of `series` (finite, positive on a log axis), padded.
fn y_range(series: &[Series], log: bool) -> (f64, f64) {
    let ok = |y: f64| y.is_finite() && (!log || y > 0.0);
    let ys = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .filter(|&y| ok(y));
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    match (lo.is_finite(), log) {
        (false, true) => (1e-3, 1.0),
        (false, false) => (0.0, 1.0),
        (true, true) => (lo / 2.0, hi * 2.0),
        (true, false) => {
            let pad = ((hi - lo) * 0.05).max(1e-3);
            (lo - pad, hi + pad)
        }
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    log: bool,
    series: &[Series],
    t1: f64,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (y0, y1) = y_range(series, log);
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55);
    // The two axis kinds are different types; one generic body draws on either.
    if log {
        let chart = builder.build_cartesian_2d(0f64..t1, (y0..y1).log_scale())?;
        draw_series_on(chart, series, log, (y0, y1))
    } else {
        let chart = builder.build_cartesian_2d(0f64..t1, y0..y1)?;
        draw_series_on(chart, series, log, (y0, y1))
    }
}

/// Draws the mesh, `series` (clamped into `y0..=y1`, gaps left open, few points marked) and
/// the legend on `chart`, whichever kind of y axis it has.
fn draw_series_on<'a, DB, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    series: &[Series],
    log: bool,
    (y0, y1): (f64, f64),
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut mesh = chart.configure_mesh();
    mesh.x_desc("timesteps")
        .x_label_formatter(&|x| format!("{:.0}k", x / 1000.0));
    if log {
        // The log axis's ticks are powers of ten computed in floating point (9.99…e-5 for
        // 10⁻⁴); the default label prints every digit of them.
        mesh.y_label_formatter(&|y| log_tick(*y));
    }
    mesh.draw()?;
    for (i, (name, pts)) in series.iter().enumerate() {
        let c = Palette99::pick(i).to_rgba();
        for run in finite_runs(pts, log) {
            let run: Vec<(f64, f64)> = run.iter().map(|&(x, y)| (x, y.clamp(y0, y1))).collect();
            if run.len() <= MARKED_POINTS {
                chart.draw_series(run.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
            }
            chart.draw_series(LineSeries::new(run, c.stroke_width(2)))?;
        }
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// A log axis's tick label: three significant digits, the trailing zeros dropped, and powers of
/// ten below 10⁻³ or from 10⁴ up in scientific notation (`1e-4`).
fn log_tick(y: f64) -> String {
    if y == 0.0 || !y.is_finite() {
        return format!("{y}");
    }
    let e = y.abs().log10().floor();
    if (-3.0..4.0).contains(&e) {
        // `e` is an integer in -3..=3 here, so the cast is exact and the count 0..=5.
        let decimals = (2.0 - e).max(0.0) as usize;
        let s = format!("{y:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{y:.0e}")
    }
}

/// The stretches of `pts` between non-finite values (or non-positive ones on a log axis), so a
/// missing figure leaves a gap instead of a line to zero. A lone point is drawn as a stretch
/// of one (a probe series may have only a few).
fn finite_runs(pts: &[(f64, f64)], log: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for &(x, y) in pts {
        if y.is_finite() && (!log || y > 0.0) {
            if let Some(last) = out.last_mut() {
                last.push((x, y));
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_median_skips_gaps() {
        let x = [1.0, f64::NAN, 5.0, 3.0, 100.0];
        assert_eq!(moving_median(&x, 0, 3), 1.0);
        assert_eq!(moving_median(&x, 2, 3), 5.0);
        assert_eq!(moving_median(&x, 4, 3), 5.0);
        assert!(moving_median(&[f64::NAN], 0, 1).is_nan());
    }

    #[test]
    fn log_ticks_print_the_power_of_ten_not_its_rounding() {
        assert_eq!(log_tick(9.999999999999999e-5), "1e-4");
        assert_eq!(log_tick(9.999999999999999e-6), "1e-5");
        assert_eq!(log_tick(0.0010000000000000002), "0.001");
        assert_eq!(log_tick(0.1), "0.1");
        assert_eq!(log_tick(1.0), "1");
        assert_eq!(log_tick(250.0), "250");
        assert_eq!(log_tick(2.5e3), "2500");
        assert_eq!(log_tick(1e4), "1e4");
    }

    #[test]
    fn gaps_split_runs_and_log_axes_drop_non_positive_values() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 0.0),
            (4.0, 3.0),
        ];
        assert_eq!(finite_runs(&pts, false).len(), 2);
        assert_eq!(
            finite_runs(&pts, true),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0)], vec![(4.0, 3.0)]]
        );
        let (lo, hi) = y_range(&[("a", pts.to_vec())], true);
        assert!(lo > 0.0 && hi >= 3.0);
    }
}
