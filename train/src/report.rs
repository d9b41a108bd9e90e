//! Training logs as CSV, "timesteps to 800 mean reward" from a log, and the Fig. 3-style
//! convergence plot (mean over seeds with a ±1σ band).

use std::path::Path;

use plotters::prelude::*;

use super::error::{io_err, Result, TrainError};
use super::ppo::trainer::{LogRow, LOG_HEADER};

/// The mean reward the paper's convergence figure counts to.
pub const REWARD_THRESHOLD: f32 = 800.0;
/// Episodes a moving-mean row must cover to count (SPEC §4: the last 20 episodes, a full window).
pub const FULL_WINDOW_EPISODES: u64 = 20;

/// Writes `rows` as CSV (header [`LOG_HEADER`]) and as a TensorBoard event file beside it
/// (`tensorboard::events_path`).
pub fn write_log(path: &Path, rows: &[LogRow]) -> Result<()> {
    let mut s = String::with_capacity(64 * (rows.len() + 1));
    s.push_str(LOG_HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    write_text(path, &s)?;
    let events = super::tensorboard::event_file(&super::tensorboard::ppo_events(rows));
    super::tensorboard::write_beside(path, &events)?;
    Ok(())
}

/// Writes `text` to `path`, creating its folder.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| io_err(path, e))
}

/// Whether `header` heads a training log: [`LOG_HEADER`], or its first ten columns (SAC's
/// log, and PPO logs written before the diagnostics).
fn is_log_header(header: &str) -> bool {
    let cols: Vec<&str> = header.split(',').collect();
    let want: Vec<&str> = LOG_HEADER.split(',').collect();
    cols.len() >= 10 && want.starts_with(&cols)
}

/// A training log's text, its header checked ([`is_log_header`]).
fn read_log_text(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    if !text
        .lines()
        .next()
        .map(str::trim)
        .is_some_and(is_log_header)
    {
        return Err(TrainError::Checkpoint(format!(
            "{}: not a training log (header differs)",
            path.display()
        )));
    }
    Ok(text)
}

/// Every row of a PPO log file (a log older than the diagnostics reads NaN for them).
pub fn read_log(path: &Path) -> Result<Vec<LogRow>> {
    let text = read_log_text(path)?;
    let lines = text.lines().skip(1);
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            LogRow::parse(l).ok_or_else(|| {
                TrainError::Checkpoint(format!("{}: bad row {}", path.display(), i + 2))
            })
        })
        .collect()
}

/// (timesteps, mean_reward_20) of every row of a log file.
pub fn read_curve(path: &Path) -> Result<Curve> {
    let text = read_log_text(path)?;
    let lines = text.lines().skip(1);
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let mut f = line.split(',');
        let bad = || TrainError::Checkpoint(format!("{}: bad row {}", path.display(), i + 2));
        let ts: u64 = f.next().and_then(|x| x.parse().ok()).ok_or_else(bad)?;
        let episodes: u64 = f.next().and_then(|x| x.parse().ok()).ok_or_else(bad)?;
        let reward = match f.next().map(str::trim) {
            // No episode has ended yet: the row has no mean reward (SAC's first rows).
            Some("") => None,
            Some(x) => Some(x.parse::<f32>().map_err(|_| bad())?),
            None => return Err(bad()),
        };
        // SPEC §4: the moving mean of the last 20 episodes, over full windows only; a row
        // averaging fewer is not that mean.
        if let (Some(r), true) = (reward, episodes >= FULL_WINDOW_EPISODES) {
            out.push((ts, r));
        }
    }
    Ok(out)
}

/// The first logged timestep at which the 20-episode mean reward reached `threshold`.
pub fn timesteps_to(curve: &[(u64, f32)], threshold: f32) -> Option<u64> {
    curve
        .iter()
        .find(|(_, r)| r.is_finite() && *r >= threshold)
        .map(|(t, _)| *t)
}

/// Mean and σ over `curves` on the grid of the first curve's timesteps (a curve shorter than
/// the grid holds its last value; NaN rows are skipped).
pub fn mean_band(curves: &[Curve]) -> Band {
    let Some(grid) = curves.first() else {
        return Vec::new();
    };
    grid.iter()
        .filter_map(|&(t, _)| {
            let vals: Vec<f64> = curves
                .iter()
                .filter_map(|c| {
                    c.iter()
                        .rev()
                        .find(|(ts, r)| *ts <= t && r.is_finite())
                        .map(|(_, r)| f64::from(*r))
                })
                .collect();
            if vals.is_empty() {
                return None;
            }
            let n = vals.len() as f64;
            let m = vals.iter().sum::<f64>() / n;
            let sd = (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt();
            Some((t, m as f32, sd as f32))
        })
        .collect()
}

/// One learning curve: (timesteps, mean_reward_20) per log row.
pub type Curve = Vec<(u64, f32)>;

/// Mean and σ per grid timestep.
pub type Band = Vec<(u64, f32, f32)>;

/// Fig. 3: mean episodic reward against timesteps, one line per method with its ±1σ band.
pub fn plot_convergence(methods: &[(String, Vec<Curve>)], path: &Path) -> Result<()> {
    let err = |e: &dyn std::fmt::Debug| TrainError::Io {
        path: path.display().to_string(),
        reason: format!("{e:?}"),
    };
    let bands: Vec<(String, Band)> = methods
        .iter()
        .map(|(m, c)| (m.clone(), mean_band(c)))
        .collect();
    let all = bands.iter().flat_map(|(_, b)| b.iter());
    let (mut t1, mut y0, mut y1) = (1u64, f32::INFINITY, f32::NEG_INFINITY);
    for &(t, m, s) in all {
        t1 = t1.max(t);
        y0 = y0.min(m - s);
        y1 = y1.max(m + s);
    }
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    y1 = y1.max(REWARD_THRESHOLD + 50.0);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    let root = BitMapBackend::new(path, (1000, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Convergence: mean episodic reward (20 episodes), ±1σ over seeds",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0u64..t1, y0..y1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("timesteps")
        .y_desc("mean episodic reward")
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            [(0, REWARD_THRESHOLD), (t1, REWARD_THRESHOLD)],
            BLACK.mix(0.4),
        ))
        .map_err(|e| err(&e))?
        .label("800")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
    for (i, (name, band)) in bands.iter().enumerate() {
        let col = Palette99::pick(i).to_rgba();
        let mut poly: Vec<(u64, f32)> = band.iter().map(|&(t, m, s)| (t, m + s)).collect();
        poly.extend(band.iter().rev().map(|&(t, m, s)| (t, m - s)));
        chart
            .draw_series(std::iter::once(Polygon::new(poly, col.mix(0.2).filled())))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(
                band.iter().map(|&(t, m, _)| (t, m)),
                col.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TRN-038: "timesteps to 800" is the first logged timestep whose moving mean reaches the
    /// threshold (NaN rows skipped; never reached: none), and the ±1σ band is the mean and
    /// population σ over seeds on the first curve's grid, a shorter curve holding its last value.
    #[test]
    fn trn_038_timesteps_to_threshold_and_band_match_hand_computed() {
        let c = vec![(100, 700.0), (200, f32::NAN), (300, 800.0), (400, 900.0)];
        assert_eq!(timesteps_to(&c, 800.0), Some(300));
        assert_eq!(timesteps_to(&c, 950.0), None);
        assert_eq!(timesteps_to(&[], 800.0), None);
        let a = vec![(100, 1.0), (200, 3.0), (300, 5.0)];
        let b = vec![(100, 3.0), (200, 5.0)];
        // At 300, b holds 5: mean 5, σ 0. At 100: mean 2, σ 1. At 200: mean 4, σ 1.
        assert_eq!(
            mean_band(&[a, b]),
            vec![(100, 2.0, 1.0), (200, 4.0, 1.0), (300, 5.0, 0.0)]
        );
        assert!(mean_band(&[]).is_empty());
    }
    /// TRN-069: the log reader keeps only full 20-episode windows (SPEC §4): a row whose mean
    /// covers fewer episodes, however high, is no point of the curve, so a run that starts
    /// from a clone and finishes one good episode early has not converged at that step.
    #[test]
    fn trn_069_only_full_windows_count_toward_convergence() {
        let dir = std::env::temp_dir().join(format!("aeronav-trn068-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m-seed1.csv");
        let row = |ts: u64, eps: u64, r: &str| format!("{ts},{eps},{r},0.5,0,0,0,0,0,100\n");
        let text = format!(
            "{LOG_HEADER}\n{}{}{}{}",
            row(256, 0, "NaN"),
            row(3072, 1, "824.7"),
            row(20480, 19, "850"),
            row(40960, 20, "790"),
        ) + &row(61440, 25, "805");
        std::fs::write(&path, text).unwrap();
        let curve = read_curve(&path).unwrap();
        assert_eq!(curve, vec![(40960, 790.0), (61440, 805.0)]);
        assert_eq!(timesteps_to(&curve, REWARD_THRESHOLD), Some(61440));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// TRN-026: a log row logged before any episode ended (empty mean reward, SAC's first rows)
    /// is no point of the curve, not an error; a malformed row still is.
    #[test]
    fn trn_026_rows_without_a_finished_episode_are_skipped() {
        let dir = std::env::temp_dir().join(format!("aeronav-trn026-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("log.csv");
        std::fs::write(
            &p,
            format!(
                "{LOG_HEADER}\n500,0,,,0.7,6.0,-10.6,,,0.4\n1000,20,-12.5,0,0.6,1.6,-9.3,,,4.4\n"
            ),
        )
        .unwrap();
        assert_eq!(read_curve(&p).unwrap(), vec![(1000, -12.5)]);
        std::fs::write(&p, format!("{LOG_HEADER}\n500,0,x,,0.7\n")).unwrap();
        assert!(read_curve(&p).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
