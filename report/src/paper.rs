//! `docs/results.md`: the paper's Tables I and II, Figs. 1, 3 and 4, per-fault-type
//! figures, collisions near faults and the latency breakdown, regenerated from one evaluation
//! campaign and printed beside the paper's numbers. Every figure in the text is computed here
//! from the campaign's metrics; the discussion only compares those numbers.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use fsw::Mode;

use crate::stats::{bootstrap_mean, wilson, Interval};
use sim_harness::sil::campaign::{CampaignResult, MethodRun};
use sim_harness::sil::error::SilError;
use sim_harness::sil::executive::{EpisodeResult, Outcome};
use sim_harness::sil::metrics::{
    percentile, EpisodeMetrics, Recovery, DETECTION_GRACE_S, FINAL_APPROACH_M,
};
use stack::method::{Method, MethodError};

mod compared;
mod discussion;
mod fig4;
mod manifests;
pub mod paired;
mod tables;

pub use compared::*;
pub use discussion::*;
pub use fig4::*;
pub use manifests::*;
pub use tables::*;

/// The paper's Table I (SPEC §3): method, success %, mean recovery s, timesteps to 800 reward
/// (`None`: not applicable), decision latency ms (Jetson Orin NX).
pub const PAPER_TABLE_I: [(Method, f64, f64, Option<f64>, f64); 4] = [
    (Method::Mpc, 71.4, 5.07, None, 8.7),
    (Method::PpoCnn, 78.1, 3.91, Some(1.73e6), 11.2),
    (Method::SacCnn, 84.7, 2.64, Some(1.51e6), 14.6),
    (Method::TaPpo, 89.2, 1.82, Some(1.24e6), 23.4),
];
/// A Table I row of the paper: success %, recovery s, timesteps to 800, latency ms.
type PaperRowI = (f64, f64, Option<f64>, f64);

/// The paper's Table II (SPEC §3): success % of the full model and its ablations.
pub const PAPER_TABLE_II: [(Method, f64); 5] = [
    (Method::TaPpo, 89.2),
    (Method::TaPpoNoVit, 83.6),
    (Method::TaPpoNoLstm, 86.1),
    (Method::TaPpoNoFdrm, 80.3),
    (Method::TaPpoNoVitNoLstm, 79.4),
];
/// The paper's latency breakdown on a Jetson Orin NX, ms (SPEC §3): ViT, policy, FDRM, total.
pub const PAPER_LATENCY_MS: [(&str, f64); 4] = [
    ("perception (ViT)", 16.1),
    ("policy", 4.8),
    ("detector (FDRM)", 2.5),
    ("total", 23.4),
];
/// The paper's share of the no-fault-module collisions within 2 s of a fault, % (paper §IV).
pub const PAPER_COLLISION_SHARE_NO_FDRM_PCT: f64 = 64.0;
/// The paper's detection latency range, s (SPEC §3).
pub const PAPER_DETECTION_S: (f64, f64) = (0.6, 1.4);
/// Fig. 4's scripted sequence (the paper's §IV-D): LiDAR blackout, IMU bias jump of 0.3 °/s,
/// RGB-D noise with a radiation spike, at these onsets, s.
pub const FIG4_ONSETS_S: [f32; 3] = [20.0, 55.0, 90.0];

/// Where `timesteps_to_800` of a learned method comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Convergence {
    /// Not a learned method.
    NotApplicable,
    /// No `<method>.manifest.json` beside the weights.
    NoManifest,
    /// The run started from an imitation (behaviour cloning, DAgger, or an adopted clone): it
    /// has not converged at step 0, and its timesteps to 800 would measure the clone (SPEC §4).
    ImitationStart,
    /// The manifest says the moving mean never reached 800.
    NotReached,
    /// Timesteps until the moving mean reached 800.
    Reached(f64),
    /// The manifest is there but unreadable.
    Unreadable(String),
}

/// Whether a training manifest describes a run that started from an imitation: an adopted
/// clone (`imitation_from`) or behaviour-cloning samples of its own (`bc_samples` > 0).
fn started_from_imitation(manifest: &serde_json::Value) -> bool {
    let adopted = manifest.get("imitation_from").is_some_and(|v| !v.is_null());
    let cloned = manifest
        .get("bc_samples")
        .and_then(serde_json::Value::as_u64)
        .is_some_and(|n| n > 0);
    adopted || cloned
}

/// Reads `timesteps_to_800` from `<weights_dir>/<method>.manifest.json` (SPEC §4: the 20-episode
/// moving mean over full windows); a run that started from an imitation reports that instead.
pub fn convergence(method: Method, weights_dir: &Path) -> Convergence {
    if !method.needs_weights() {
        return Convergence::NotApplicable;
    }
    let p = weights_dir.join(format!("{}.manifest.json", method.weights_method().name()));
    let Ok(text) = fs::read_to_string(&p) else {
        return Convergence::NoManifest;
    };
    match serde_json::from_str::<serde_json::Value>(&text) {
        Ok(v) if started_from_imitation(&v) => Convergence::ImitationStart,
        Ok(v) => match v.get("timesteps_to_800") {
            Some(serde_json::Value::Null) => Convergence::NotReached,
            Some(x) => x.as_f64().map_or_else(
                || Convergence::Unreadable("timesteps_to_800 is not a number".into()),
                Convergence::Reached,
            ),
            None => Convergence::Unreadable("no timesteps_to_800 field".into()),
        },
        Err(e) => Convergence::Unreadable(e.to_string()),
    }
}

/// How and where the numbers were produced.
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// CPU, cores, load.
    pub machine: String,
    /// `git rev-parse HEAD` (and whether the tree was dirty).
    pub commit: String,
    /// The commands, one a line.
    pub commands: Vec<String>,
    /// Wall time of the evaluation, s.
    pub wall_s: f64,
    /// Episodes flown in this invocation.
    pub flown: usize,
    /// Episodes read back from the run folder (finished by an earlier invocation).
    pub reused: usize,
    /// UTC date of the run.
    pub date: String,
}

/// Everything `docs/results.md` is written from.
pub struct PaperInputs<'a> {
    /// The evaluation campaign.
    pub result: &'a CampaignResult,
    /// Episodes run at once.
    pub threads: usize,
    /// The Fig. 4 multi-fault episode, and the method that flew it.
    pub fig4: Option<&'a EpisodeResult>,
    /// Weights folder (for the manifests).
    pub weights_dir: &'a Path,
    /// `docs/latency.md`, if present.
    pub latency_md: Option<String>,
    /// `docs/reliability.md`, if present (the radiation-upset table).
    pub reliability_md: Option<String>,
    /// `docs/figures/fig3_convergence.png` exists.
    pub fig3_present: bool,
    /// Provenance.
    pub provenance: Provenance,
}

fn pct(i: Interval) -> String {
    format!(
        "{:.1} [{:.1}, {:.1}]",
        100.0 * i.value,
        100.0 * i.lo,
        100.0 * i.hi
    )
}

fn secs(i: Interval) -> String {
    format!("{:.2} [{:.2}, {:.2}]", i.value, i.lo, i.hi)
}

/// Success rate with its Wilson interval.
pub fn success_interval(metrics: &[EpisodeMetrics]) -> Option<Interval> {
    let k = metrics
        .iter()
        .filter(|m| m.outcome == Outcome::Success)
        .count();
    wilson(k, metrics.len())
}

/// The share of faults that left the flight undisturbed, and what it means when there are any.
fn quick_recoveries(quick: usize, n: usize) -> String {
    if quick == 0 {
        format!("None of the {n} faulted episodes recovered within 0.5 s of the onset.")
    } else {
        format!(
            "{quick} of {n} faulted episodes recovered within 0.5 s of the onset: in those the fault \
             did not change what the stack flew (Nominal, its command within ε of its shadow's)."
        )
    }
}

/// An episode's restricted recovery time, s ([`sim_harness::sil::metrics::restricted_recovery_s`]):
/// its recovery time, or the rest of the episode if it never recovered; `None` when its fault did
/// not fire.
fn recovered_s(m: &EpisodeMetrics) -> Option<f64> {
    m.recovery_s.map(f64::from)
}

/// Restricted recovery times of the faulted episodes, s.
pub fn recovery_times(metrics: &[EpisodeMetrics]) -> Vec<f64> {
    metrics.iter().filter_map(recovered_s).collect()
}

fn reached(m: &EpisodeMetrics) -> bool {
    matches!(m.recovery, Some(r) if r != Recovery::FaultNotReached)
}

fn run_of(result: &CampaignResult, method: Method) -> Option<&MethodRun> {
    result
        .methods
        .iter()
        .find(|m| m.method == method)
        .and_then(|m| m.status.as_ref().ok())
}

fn why_not(result: &CampaignResult, method: Method) -> String {
    match result
        .methods
        .iter()
        .find(|m| m.method == method)
        .map(|m| &m.status)
    {
        Some(Err(MethodError::WeightsMissing { command, .. })) => {
            format!("no weights (make with `{command}`)")
        }
        Some(Err(e)) => format!("not flown: {e}"),
        Some(Ok(_)) => String::new(),
        None => "not in this campaign".into(),
    }
}

/// The whole of `docs/results.md`. `fig1` and `fig4` are the figures' paths relative to it.
pub fn render(inp: &PaperInputs, fig1: Option<&str>, fig4: Option<&str>) -> String {
    let c = &inp.result.config;
    let pv = &inp.provenance;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Results: the paper's tables and figures from our runs\n\n\
         Written by `aeronav paper`; do not edit by hand. {} episodes per method on seeds {}..{} \
         (episode i flies seed {} + i, the same for every method), one fault per episode at t ~ U({}, {}) s, \
         faults from {}. Intervals are 95%: Wilson score for rates, percentile bootstrap ({} resamples, fixed \
         seed) for means. The paper's figures are SPEC §3's copy of its Tables I and II. \
         Seeds: the page's base is fixed ({}, `RESULTS_SEED_BASE`); every shipped file was chosen on selection flights from seed {} \
         (`SELECTION_SEED_BASE`, training seeds), never on these.\n",
        c.episodes,
        c.seed,
        c.seed.wrapping_add(c.episodes as u64).wrapping_sub(1),
        c.seed,
        c.sil.env.faults.onset_s.0,
        c.sil.env.faults.onset_s.1,
        c.fault_kinds.as_ref().map_or_else(
            || "all of F (blackout, bias, noise, multi)".to_string(),
            |k| k.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
        ),
        crate::stats::BOOTSTRAP_RESAMPLES,
        sim_harness::sil::spec::RESULTS_SEED_BASE,
        sim_harness::sil::spec::SELECTION_SEED_BASE
    );
    s.push_str("## Table I: methods\n\n");
    s.push_str(&table_i(inp));
    let _ = writeln!(
        s,
        "\nSuccess: within 0.5 m of the goal with no collision. Recovery: SPEC §4 (ours; docs/sil.md \"Recovery time\"): from the onset until, held 1 s, the stack flies Nominal, its command is within 0.05 of its shadow's (the stack forked at the onset, fed the frames without the fault) and its navigation error is within its pre-fault 95th percentile; the mean is restricted: over every faulted episode, an unrecovered one counted to its end (recovered/faults: the episodes that recovered before their end). \
         \"faults\" counts the episodes whose fault fired before the episode ended. Timesteps to 800 reward: \
         SPEC §4's, the 20-episode moving mean over full windows, from `models/weights/<method>.manifest.json`; a run that started from an imitation (every shipped learned file) reads \"imitation start\": it has not converged at step 0, and the count would time the clone, not the learning. Decision latency: wall clock of one \
         decision (sensor frame in → guarded command out), each decision on one thread, {} episodes at once on this \
         CPU. `mpc-fdir` is ours (the MPC with the flight core's FDIR fed by the frame-health monitor), not in the paper.\n",
        inp.threads
    );
    s.push_str("## What each learned row is\n\n");
    s.push_str(&compared_table(inp));
    s.push_str(
        "\nRead from each method's manifest. The paper's column is its 186-token, 6-layer network trained for 2·10⁶ PPO steps; \
         every learned row here is the `small` preset, cloned from our MPC and fine-tuned briefly, so Table I compares recipes of very different budgets.\n\n",
    );
    s.push_str("## Table II: ablations\n\n");
    s.push_str(&table_ii(inp));
    s.push_str("\n## Figures\n\n");
    match fig1 {
        Some(p) => {
            let _ = writeln!(
                s,
                "**Fig. 1** (one evaluation episode, top-down: debris, LiDAR rays after the fault, the flight coloured by mode, the fault marker):\n\n![Fig. 1]({p})\n"
            );
        }
        None => s.push_str("**Fig. 1**: no method flew.\n\n"),
    }
    if inp.fig3_present {
        s.push_str("**Fig. 3** (convergence, ±1σ over seeds: the plot `aeronav train plot` draws from training logs; docs/training.md says which runs it shows):\n\n![Fig. 3](figures/fig3_convergence.png)\n\n");
    } else {
        s.push_str("**Fig. 3** (convergence): no plot (`aeronav train plot --logs <folder> --out docs/figures/fig3_convergence.png` draws one).\n\n");
    }
    match (fig4, inp.fig4) {
        (Some(p), Some(ep)) => {
            let on: Vec<String> = ep
                .reset
                .faults
                .iter()
                .map(|f| format!("{:.0}", f.onset_s))
                .collect();
            let _ = writeln!(
                s,
                "**Fig. 4** ({}, scripted multi-fault sequence as the paper's: LiDAR blackout, IMU bias jump of {FIG4_BIAS_DPS} °/s, \
                 RGB-D noise with a radiation spike, at {} s; rows: score/τ per channel and overall, bottom row the mode, \
                 green triangles the switches into SafeHold/MpcFallback, black lines onsets, grey lines clears):\n\n![Fig. 4]({p})\n",
                ep.method.name(),
                on.join(", ")
            );
            s.push_str("| fault | onset s | latched after s | back to Nominal after s |\n|---|---|---|---|\n");
            for (k, o, d, b) in event_detections(ep) {
                let f = |v: Option<f32>| v.map_or_else(|| "—".to_string(), |x| format!("{x:.2}"));
                let _ = writeln!(s, "| {k} | {o:.1} | {} | {} |", f(d), f(b));
            }
            s.push('\n');
        }
        _ => s.push_str("**Fig. 4**: no method with a fault module flew.\n\n"),
    }
    s.push_str("## Per fault type\n\n");
    s.push_str(&per_fault_table(inp.result));
    s.push_str("\n## Detection (methods with a fault module)\n\n");
    s.push_str(&detection_table(inp.result, inp.result.config.sil.env.dt_s));
    s.push_str(
        "\nDetected: the latch set at or after the onset and before the fault's end + 1 s; latency from the onset. \
         False latches: latch events before the onset, per hour of flight before it (the nominal part of every episode). The paper detects 0.6–1.4 s after injection.\n",
    );
    let _ = write!(
        s,
        "\n## Recovery and the final approach (ours)\n\n{}\nFrom the first cycle within {FINAL_APPROACH_M:.0} m of the goal to the goal, over the successes. \
         A fault whose onset falls that close leaves little flight to recover in, and its restricted time is capped by the episode's end; \
         the last two columns split Table I's mean recovery there.\n",
        final_approach_table(inp.result)
    );
    let _ = write!(
        s,
        "\n## ta-ppo's recovery against each method's, seed by seed (ours)\n\n{}\nTable I's means average over each method's own faults; here both methods met the same fault at the same onset. \
         Pairs: the seeds whose fault both reached, restricted times (an unrecovered fault counts to its episode's end), the interval a percentile bootstrap of the per-seed differences (negative: ta-ppo recovered sooner); \
         an interval that holds 0 is a difference this campaign does not separate. \
         Per-episode figures of every method: [`{EPISODES_CSV}`]({EPISODES_CSV}).\n",
        paired::paired_table(inp.result, Method::TaPpo, inp.result.config.sil.env.dt_s)
    );
    s.push_str("\n## Collisions within 2 s of a fault, with and without a fault module\n\n");
    s.push_str(&collision_table(inp.result));
    let _ = writeln!(
        s,
        "\nShare: of the episodes that ended in a collision, those whose collision came within 2 s after the fault's onset. \
         The paper: {PAPER_COLLISION_SHARE_NO_FDRM_PCT:.0} % of the collisions without the fault module (TA-PPO w/o FDRM) came within 2 s of a fault.\n"
    );
    s.push_str("## Latency breakdown\n\n");
    s.push_str(&latency_section(inp.latency_md.as_deref()));
    s.push_str("\n## Radiation upsets (ours)\n\n");
    s.push_str(&upset_section(inp.reliability_md.as_deref()));
    s.push_str("\n## Discussion (generated from the numbers above)\n\n");
    s.push_str(&discussion(inp));
    s.push_str("\n## Provenance\n\n");
    let _ = writeln!(
        s,
        "- machine: {}\n- commit: {}\n- date: {}\n- evaluation wall time: {:.1} s ({} episodes flown now, {} read back from the run folder)",
        pv.machine, pv.commit, pv.date, pv.wall_s, pv.flown, pv.reused
    );
    let flying = inp
        .result
        .methods
        .iter()
        .filter(|m| m.status.is_ok())
        .count();
    if pv.flown > 0 && flying > 0 {
        // The wall includes the Fig. 4 episode, so this slightly overestimates.
        let per_episode = pv.wall_s / pv.flown as f64;
        let full = per_episode * (500 * flying) as f64;
        let _ = writeln!(
            s,
            "- full 500-episode run of the {flying} method(s) that fly here, at this run's rate ({per_episode:.2} s of wall \
             time per episode with {} at once): about {:.1} h",
            inp.threads,
            full / 3600.0
        );
    }
    s.push_str("- commands:\n\n```sh\n");
    for cmd in &pv.commands {
        let _ = writeln!(s, "{cmd}");
    }
    s.push_str("```\n");
    s
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SilError + '_ {
    move |source| SilError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The episode Fig. 1 shows: the first episode of the first of ta-ppo, mpc-fdir, the rest that
/// flew.
pub fn fig1_episode(result: &CampaignResult) -> Option<&EpisodeResult> {
    let mut order = vec![Method::TaPpo, Method::MpcFdir];
    order.extend(result.methods.iter().map(|m| m.method));
    order
        .into_iter()
        .find_map(|m| run_of(result, m).and_then(|r| r.episodes.first()))
}

/// The per-episode CSV the results page is computed from, relative to the page's folder: a
/// reader can redo any of its figures without flying the campaign again.
pub const EPISODES_CSV: &str = "eval/results-episodes.csv";

/// Writes `md`, the per-episode CSV beside it ([`EPISODES_CSV`]) and the figures under `fig_dir`
/// (`fig1_trajectory.png`, `fig4_multifault_heatmap.png`); returns the files written.
pub fn write_results(
    inp: &PaperInputs,
    md: &Path,
    fig_dir: &Path,
) -> Result<Vec<PathBuf>, SilError> {
    fs::create_dir_all(fig_dir).map_err(io(fig_dir))?;
    let rel = |p: &Path| -> String {
        let base = md.parent().unwrap_or(Path::new(""));
        p.strip_prefix(base).unwrap_or(p).display().to_string()
    };
    let mut files = Vec::new();
    let mut fig1 = None;
    if let Some(ep) = fig1_episode(inp.result) {
        let p = fig_dir.join("fig1_trajectory.png");
        crate::plots::trajectory(ep, &p)?;
        fig1 = Some(rel(&p));
        files.push(p);
    }
    let mut fig4 = None;
    if let Some(ep) = inp.fig4 {
        let p = fig_dir.join("fig4_multifault_heatmap.png");
        let tau = crate::plots::channel_tau(inp.result, ep.method);
        crate::plots::heatmap(ep, inp.result.config.sil.env.dt_s, &tau, &p)?;
        fig4 = Some(rel(&p));
        files.push(p);
    }
    let base = md.parent().unwrap_or(Path::new(""));
    let csv = base.join(EPISODES_CSV);
    if let Some(parent) = csv.parent() {
        fs::create_dir_all(parent).map_err(io(parent))?;
    }
    fs::write(&csv, crate::campaign::episodes_csv(inp.result)).map_err(io(&csv))?;
    files.push(csv);
    fs::write(md, render(inp, fig1.as_deref(), fig4.as_deref())).map_err(io(md))?;
    files.push(md.to_path_buf());
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::quick_recoveries;
    use super::{convergence, convergence_cell, Convergence};
    use stack::method::Method;

    /// RES-008: Table I's convergence cell follows SPEC §4: a run that started from an
    /// imitation (an adopted clone, or behaviour-cloning samples of its own) reads "imitation
    /// start", never a timestep count; a from-scratch run reads its timesteps to 800 or "not
    /// reached"; the MPC methods have none.
    #[test]
    fn res_008_convergence_cell_reports_an_imitation_start_not_a_count() {
        let dir = std::env::temp_dir().join(format!("aeronav-res008-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |m: Method, body: &str| {
            std::fs::write(dir.join(format!("{}.manifest.json", m.name())), body).unwrap()
        };
        write(
            Method::TaPpo,
            r#"{"imitation_from": "runs/x/imitation.safetensors", "bc_samples": 0, "timesteps_to_800": 3072}"#,
        );
        write(
            Method::SacCnn,
            r#"{"bc_samples": 30458, "timesteps_to_800": null}"#,
        );
        write(
            Method::PpoCnn,
            r#"{"imitation_from": null, "bc_samples": 0, "timesteps_to_800": 1240000}"#,
        );
        write(
            Method::TaPpoNoLstm,
            r#"{"bc_samples": 0, "timesteps_to_800": null}"#,
        );
        let cell = |m: Method| convergence_cell(&convergence(m, &dir));
        assert_eq!(
            convergence(Method::TaPpo, &dir),
            Convergence::ImitationStart
        );
        assert_eq!(cell(Method::TaPpo), "imitation start");
        assert_eq!(cell(Method::SacCnn), "imitation start");
        assert_eq!(cell(Method::PpoCnn), "1.24M");
        assert_eq!(cell(Method::TaPpoNoLstm), "not reached");
        assert_eq!(cell(Method::Mpc), "—");
        assert_eq!(cell(Method::TaPpoNoVit), "no manifest");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// RES-005: the "fault did not change the flight" reading is only given when some faulted
    /// episodes recovered at once; with none, the page says so instead.
    #[test]
    fn res_005_quick_recovery_reading_only_when_there_are_quick_ones() {
        let none = quick_recoveries(0, 2);
        assert_eq!(
            none,
            "None of the 2 faulted episodes recovered within 0.5 s of the onset."
        );
        let some = quick_recoveries(71, 82);
        assert!(some.starts_with("71 of 82 faulted episodes recovered within 0.5 s"));
        assert!(some.contains("did not change what the stack flew"));
    }
}
