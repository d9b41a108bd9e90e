//! The latency budget report of a real-time campaign (`aeronav sil --realtime`): per method and
//! rate group, the execution time's p50 / p99 / max against the group's budget, the slips, and
//! the share of frames that met every budget, as a markdown table and a PNG histogram per group.

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use sim_harness::sil::budget::BudgetSummary;
use sim_harness::sil::campaign::CampaignResult;
use sim_harness::sil::error::SilError;
use stack::Method;

use fsw::rate_groups::RATE_GROUPS;

/// Each method that flew in real time, with its summary.
pub fn summaries(result: &CampaignResult) -> Vec<(Method, BudgetSummary)> {
    result
        .methods
        .iter()
        .filter_map(|m| {
            let run = m.status.as_ref().ok()?;
            let s = BudgetSummary::of(run.episodes.iter().filter_map(|e| e.budget.as_ref()))?;
            Some((m.method, s))
        })
        .collect()
}

/// The budget table (`None` if no episode flew in real time).
pub fn markdown(result: &CampaignResult) -> Option<String> {
    let rows = summaries(result);
    if rows.is_empty() {
        return None;
    }
    let ms = |us: f64| us / 1000.0;
    let mut s = String::from(
        "| method | group | budget ms | runs | p50 ms | p99 ms | max ms | slips | frames within every budget | frames started late |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (method, b) in &rows {
        for (i, g) in b.groups.iter().enumerate() {
            let frames = if i == 0 {
                format!(
                    "{} of {} ({:.2} %) | {}",
                    b.frames_met,
                    b.frames,
                    100.0 * f64::from(b.frames_met) / f64::from(b.frames.max(1)),
                    b.frames_late
                )
            } else {
                "| ".to_string()
            };
            s.push_str(&format!(
                "| {} | {} | {:.1} | {} | {:.3} | {:.3} | {:.3} | {} | {frames} |\n",
                method.name(),
                g.name,
                ms(f64::from(g.budget_us)),
                g.runs,
                ms(g.p50_us),
                ms(g.p99_us),
                ms(f64::from(g.max_us)),
                g.slips,
            ));
        }
    }
    Some(s)
}

/// Bins of the histogram per group.
const BINS: usize = 60;

/// One histogram panel per rate group: each method's execution times, the budget as a red line.
pub fn histogram(result: &CampaignResult, path: &Path) -> Result<(), SilError> {
    let err = crate::plots::plot_err(path);
    let root = BitMapBackend::new(path, (1000, 300 * RATE_GROUPS.len() as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let panels = root.split_evenly((RATE_GROUPS.len(), 1));
    // No red: the budget line is red.
    let palette = [
        RGBColor(30, 110, 200),
        RGBColor(20, 150, 60),
        RGBColor(140, 60, 170),
        RGBColor(230, 150, 0),
    ];
    let runs: Vec<_> = result
        .methods
        .iter()
        .filter_map(|m| Some((m.method, m.status.as_ref().ok()?)))
        .collect();
    for (spec, panel) in RATE_GROUPS.iter().zip(panels.iter()) {
        let i = spec.id.index();
        let budget_ms = f64::from(spec.budget_us) / 1000.0;
        let max_ms = runs
            .iter()
            .flat_map(|(_, r)| r.episodes.iter())
            .filter_map(|e| e.budget.as_ref())
            .flat_map(|b| b.exec_us[i].iter().copied())
            .max()
            .map_or(0.0, |us| f64::from(us) / 1000.0);
        let x_max = (1.15 * budget_ms).max(1.05 * max_ms);
        let width = x_max / BINS as f64;
        let counts: Vec<(Method, Vec<u32>)> = runs
            .iter()
            .map(|(m, r)| {
                let mut c = vec![0u32; BINS];
                for us in r
                    .episodes
                    .iter()
                    .filter_map(|e| e.budget.as_ref())
                    .flat_map(|b| b.exec_us[i].iter())
                {
                    let k = ((f64::from(*us) / 1000.0 / width) as usize).min(BINS - 1);
                    c[k] += 1;
                }
                (*m, c)
            })
            .collect();
        let y_max = counts
            .iter()
            .flat_map(|(_, c)| c.iter().copied())
            .max()
            .unwrap_or(1)
            .max(1);
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!(
                    "{} group ({} Hz): execution time per run, budget {budget_ms:.0} ms",
                    spec.name,
                    spec.rate_hz()
                ),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..x_max, (0.8f64..f64::from(y_max) * 1.5).log_scale())
            .map_err(&err)?;
        chart
            .configure_mesh()
            .x_desc("ms")
            .y_desc("runs")
            .draw()
            .map_err(&err)?;
        for (k, (m, c)) in counts.iter().enumerate() {
            let colour = palette[k % palette.len()];
            let pts: Vec<(f64, f64)> = c
                .iter()
                .enumerate()
                .flat_map(|(b, &n)| {
                    let y = f64::from(n).max(0.8);
                    [(b as f64 * width, y), ((b + 1) as f64 * width, y)]
                })
                .collect();
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(&err)?
                .label(m.name())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        chart
            .draw_series(LineSeries::new(
                [(budget_ms, 0.8), (budget_ms, f64::from(y_max) * 1.5)],
                RED.stroke_width(2),
            ))
            .map_err(&err)?
            .label("budget")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(&err)?;
    }
    root.present().map_err(&err)
}

/// Writes `budget.md` and `budget.png` into `out` when the campaign flew in real time; returns
/// the files written (none otherwise).
pub fn write(result: &CampaignResult, out: &Path) -> Result<Vec<PathBuf>, SilError> {
    let Some(table) = markdown(result) else {
        return Ok(Vec::new());
    };
    let md = out.join("budget.md");
    let text = format!(
        "# Latency budget\n\nEach rate group's execution time under the wall clock, against its budget in the rate-group table (`fsw::rate_groups`); a run over budget is a slip. A frame started late when the host's previous frame (flight software, plant step and the shadow stack) ran past 50 ms.\n\n{table}"
    );
    std::fs::write(&md, text).map_err(|source| SilError::Io {
        path: md.display().to_string(),
        source,
    })?;
    let png = out.join("budget.png");
    histogram(result, &png)?;
    Ok(vec![md, png])
}
