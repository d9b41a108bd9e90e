//! The campaign's figures written into each learned method's manifest (`--write-manifests`),
//! and the file digests that tie them to the files that flew.

use super::*;

/// The field of `<method>.manifest.json` that [`write_manifest_evaluations`] owns; every other
/// field is the training command's.
pub const MANIFEST_EVALUATION: &str = "evaluation";

/// FNV-1a 64 of a file, hex ([`stack::manifest::file_digest`]), or `absent`.
pub fn file_digest(path: &Path) -> String {
    stack::manifest::file_digest(path).unwrap_or_else(|_| "absent".into())
}

/// What the campaign measured of one learned method's weights, in the form its manifest carries
/// outcome counts, success with its interval, recovery, detection per fault
/// type, latency, and which flights and files these are: the flight key, and FNV-1a 64 of the
/// weights and of the calibration, so that a reader can tell whether the figures belong to the
/// files beside the manifest. `invocation` is the run record of the command that flew them
/// (`aeronav paper --config <manifest>#evaluation.run` reads it back).
pub fn manifest_evaluation(
    inp: &PaperInputs,
    run: &MethodRun,
    invocation: &serde_json::Value,
) -> serde_json::Value {
    let c = &inp.result.config;
    let m = run.summary.method;
    let count = |o: Outcome| run.metrics.iter().filter(|x| x.outcome == o).count();
    let success = success_interval(&run.metrics);
    let rec = bootstrap_mean(&recovery_times(&run.metrics));
    let interval = |i: Option<Interval>, scale: f64| {
        i.map(|i| serde_json::json!([scale * i.lo, scale * i.hi]))
    };
    let per_fault: serde_json::Map<String, serde_json::Value> = by_fault_type(&run.metrics)
        .into_iter()
        .map(|(kind, ms)| {
            let v = serde_json::json!({
                "episodes": ms.len(),
                "successes": ms.iter().filter(|x| x.outcome == Outcome::Success).count(),
                "faults_reached": ms.iter().filter(|x| reached(x)).count(),
                "detected": m.has_fault_module().then(|| detected(&ms)),
            });
            (kind.to_string(), v)
        })
        .collect();
    let w = m.weights_path(inp.weights_dir);
    serde_json::json!({
        "what": format!(
            "aeronav paper: {} episodes on seeds {}..{}, one fault per episode, the SIL flight core \
             (docs/results.md, Table I/II)",
            c.episodes,
            c.seed,
            c.seed.wrapping_add(c.episodes as u64).wrapping_sub(1)
        ),
        "run": invocation,
        "commit": inp.provenance.commit,
        "machine": inp.provenance.machine,
        "date": inp.provenance.date,
        "flight_key": sim_harness::sil::spec::flight_key(c, m),
        "weights_fnv1a64": file_digest(&w),
        "calibration_fnv1a64": m.has_fault_module().then(|| file_digest(&m.calibration_path(inp.weights_dir))),
        "episodes": run.metrics.len(),
        "first_seed": c.seed,
        "success_pct": success.map(|i| 100.0 * i.value),
        "success_ci95_pct": interval(success, 100.0),
        "collided": count(Outcome::Collision),
        "out_of_workspace": count(Outcome::OutOfWorkspace),
        "truncated": count(Outcome::Truncated),
        "faults_reached": run.summary.faults_reached,
        "recovered": run.summary.recovered,
        "mean_recovery_s": rec.map(|i| i.value),
        "mean_recovery_ci95_s": interval(rec, 1.0),
        "decision_latency_p50_ms": run.summary.latency_p50_ms,
        "decision_latency_p99_ms": run.summary.latency_p99_ms,
        "per_fault": per_fault,
    })
}

/// Writes [`manifest_evaluation`] of every learned method that flew into its
/// `<weights_dir>/<method>.manifest.json` (the [`MANIFEST_EVALUATION`] field, replaced; every
/// other field kept as it was); returns the manifests written. A method without a manifest is
/// left alone: its weights were not written by a training command, so there is nothing to add
/// the figures to. A manifest that is not a JSON object is an error, and nothing is written over
/// it.
pub fn write_manifest_evaluations(
    inp: &PaperInputs,
    invocation: &serde_json::Value,
) -> Result<Vec<PathBuf>, SilError> {
    let mut written = Vec::new();
    for mr in &inp.result.methods {
        let Ok(run) = &mr.status else { continue };
        if !mr.method.needs_weights() {
            continue;
        }
        let path = manifest_path(inp.weights_dir, mr.method);
        if set_manifest_field(
            &path,
            MANIFEST_EVALUATION,
            manifest_evaluation(inp, run, invocation),
        )? {
            written.push(path);
        }
    }
    Ok(written)
}

pub use stack::manifest::manifest_path;

/// [`stack::manifest::set_field`] with the campaign's error type.
pub fn set_manifest_field(
    path: &Path,
    field: &str,
    value: serde_json::Value,
) -> Result<bool, SilError> {
    stack::manifest::set_field(path, field, value).map_err(|e| match e.kind() {
        std::io::ErrorKind::InvalidData => SilError::Record {
            path: path.display().to_string(),
            reason: e.to_string(),
        },
        _ => io(path)(e),
    })
}
