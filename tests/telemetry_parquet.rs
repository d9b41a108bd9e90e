//! SIL-095: the campaign telemetry as Parquet, read back by the parquet crate's own reader, is
//! the CSV cell for cell.

use report::campaign as report;
use sim_harness::sil::run_campaign;
use sim_harness::sil::spec::CampaignSpec;

/// SIL-095: the same columns in the same order, every value with the same bits (the shadow
/// command missing where the CSV's cells are empty), one row per cycle, in under a third of the
/// CSV's bytes.
#[test]
fn sil_095_parquet_telemetry_is_the_csv_cell_for_cell() {
    let dir = std::env::temp_dir().join(format!("aeronav-parquet-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let spec = CampaignSpec {
        methods: vec!["mpc".into(), "mpc-fdir".into()],
        max_steps: Some(200),
        fault_onset_s: Some((1.0, 3.0)),
        fault_duration_s: Some((1.0, 2.0)),
        ..CampaignSpec::new(4, 300)
    };
    let cfg = spec.config(&dir.join("no-weights"), true).expect("spec");
    let result = run_campaign(&cfg, &|_| {}).expect("campaign runs");
    let total: usize = result
        .methods
        .iter()
        .filter_map(|m| m.status.as_ref().ok())
        .flat_map(|r| &r.episodes)
        .map(|e| e.rows.len())
        .sum();
    assert!(total > 0);
    let path = dir.join("telemetry.csv");
    report::write_telemetry(&result, &path).expect("telemetry written");
    let text = std::fs::read_to_string(&path).expect("read back");
    // The shadow command is both present and missing in this campaign.
    assert!(text.lines().any(|l| l.ends_with(",,,,,,")));
    assert!(text.lines().skip(1).any(|l| !l.ends_with(",,,,,,")));
    let pq = dir.join("telemetry.parquet");
    report::write_telemetry_parquet(&result, &pq).expect("parquet written");
    let reader = parquet::file::serialized_reader::SerializedFileReader::new(
        std::fs::File::open(&pq).expect("open"),
    )
    .expect("a Parquet file");
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    let mut rows = 0;
    for (row, line) in reader.into_iter().zip(lines.by_ref()) {
        let row = row.expect("row reads");
        let names: Vec<&str> = row.get_column_iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names.join(","), header);
        let cells: Vec<String> = row
            .get_column_iter()
            .map(|(_, f)| {
                use parquet::record::Field;
                match f {
                    Field::Null => String::new(),
                    Field::Bool(b) => u8::from(*b).to_string(),
                    Field::Float(x) => x.to_string(),
                    Field::Str(s) => s.clone(),
                    Field::UByte(x) => x.to_string(),
                    Field::UShort(x) => x.to_string(),
                    Field::UInt(x) => x.to_string(),
                    Field::ULong(x) => x.to_string(),
                    other => panic!("unexpected cell {other:?}"),
                }
            })
            .collect();
        assert_eq!(cells.join(","), line);
        rows += 1;
    }
    assert_eq!(rows, total, "one Parquet row per cycle");
    let (csv_bytes, pq_bytes) = (text.len(), std::fs::metadata(&pq).expect("size").len());
    assert!(
        pq_bytes * 3 < csv_bytes as u64,
        "{pq_bytes} B of Parquet against {csv_bytes} B of CSV"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
