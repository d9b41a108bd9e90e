//! Campaign telemetry as Parquet: the CSV's columns (`sim_harness::sil::telemetry::csv_header`),
//! the same names in the same order, each with its own type (floats stay f32, flags are
//! booleans, the shadow command is optional), Snappy-compressed (text dictionary-encoded, floats
//! byte-stream split), so a 10⁴-episode campaign is a file pyarrow, polars or DuckDB reads column
//! by column, about a quarter of the CSV's size.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use fsw::icd::Channel;
use parquet::basic::{Compression, Encoding};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, FloatType, Int32Type, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::ColumnPath;

use sim_harness::sil::telemetry::CycleRow;
use sim_harness::sil::SilError;

/// Rows per row group: a reader that wants one method or a few seeds skips the rest by the
/// groups' statistics.
const ROW_GROUP_ROWS: usize = 1 << 16;

/// A column's Parquet type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// UTF-8 text.
    Text,
    /// Unsigned 64-bit (the seed).
    U64,
    /// Unsigned, at most 32 bits, of this width.
    Unsigned(u8),
    /// f32.
    F32,
    /// f32 or missing (the shadow command before a fault).
    OptionalF32,
    /// A flag.
    Bool,
}

impl Kind {
    fn declaration(self, name: &str) -> String {
        match self {
            Kind::Text => format!("REQUIRED BYTE_ARRAY {name} (UTF8);"),
            Kind::U64 => format!("REQUIRED INT64 {name} (INTEGER(64,false));"),
            Kind::Unsigned(bits) => format!("REQUIRED INT32 {name} (INTEGER({bits},false));"),
            Kind::F32 => format!("REQUIRED FLOAT {name};"),
            Kind::OptionalF32 => format!("OPTIONAL FLOAT {name};"),
            Kind::Bool => format!("REQUIRED BOOLEAN {name};"),
        }
    }
}

/// The telemetry's columns: the CSV header's names, in its order, with their types.
pub fn columns() -> Vec<(String, Kind)> {
    let mut c: Vec<(String, Kind)> = Vec::with_capacity(48);
    let mut push = |name: &str, kind| c.push((name.to_string(), kind));
    push("method", Kind::Text);
    push("seed", Kind::U64);
    push("cycle", Kind::Unsigned(32));
    push("t_s", Kind::F32);
    push("mode", Kind::Text);
    push("source", Kind::Unsigned(8));
    push("score", Kind::F32);
    for ch in Channel::ALL {
        push(&format!("score_{}", ch.name()), Kind::F32);
    }
    push("tau", Kind::F32);
    push("latched", Kind::Bool);
    for a in AXES {
        push(&format!("cmd_{a}"), Kind::F32);
    }
    push("policy_status", Kind::Unsigned(8));
    push("mpc_status", Kind::Unsigned(8));
    push("nav_valid", Kind::Bool);
    for f in ["nav_error_m", "distance_m", "clearance_m"] {
        push(f, Kind::F32);
    }
    push("fault_active", Kind::Bool);
    for ch in Channel::ALL {
        push(&format!("faulted_{}", ch.name()), Kind::Bool);
    }
    push("obstacles", Kind::Unsigned(16));
    for f in ["reward", "x_m", "y_m", "z_m"] {
        push(f, Kind::F32);
    }
    push("collided", Kind::Bool);
    push("success", Kind::Bool);
    for a in AXES {
        push(&format!("shadow_cmd_{a}"), Kind::OptionalF32);
    }
    c
}

const AXES: [&str; 6] = ["fx", "fy", "fz", "tx", "ty", "tz"];

/// One cell of a row, of its column's [`Kind`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell<'a> {
    /// [`Kind::Text`].
    Text(&'a str),
    /// [`Kind::U64`].
    U64(u64),
    /// [`Kind::Unsigned`].
    Unsigned(u32),
    /// [`Kind::F32`].
    F32(f32),
    /// [`Kind::OptionalF32`].
    OptionalF32(Option<f32>),
    /// [`Kind::Bool`].
    Bool(bool),
}

/// The row's cells, in [`columns`] order.
fn cells<'a>(method: &'a str, seed: u64, r: &CycleRow) -> Vec<Cell<'a>> {
    let mut v = Vec::with_capacity(48);
    v.extend([
        Cell::Text(method),
        Cell::U64(seed),
        Cell::Unsigned(r.cycle),
        Cell::F32(r.t_s),
        Cell::Text(r.mode.name()),
        Cell::Unsigned(u32::from(r.source)),
        Cell::F32(r.score),
    ]);
    v.extend(r.channel_scores.map(Cell::F32));
    v.extend([Cell::F32(r.tau), Cell::Bool(r.latched)]);
    v.extend(r.command.to_array().map(Cell::F32));
    v.extend([
        Cell::Unsigned(u32::from(r.policy_status)),
        Cell::Unsigned(u32::from(r.mpc_status)),
        Cell::Bool(r.nav_valid),
        Cell::F32(r.nav_error_m),
        Cell::F32(r.distance_m),
        Cell::F32(r.clearance_m),
        Cell::Bool(r.fault_active),
    ]);
    v.extend(r.faulted.map(Cell::Bool));
    v.push(Cell::Unsigned(u32::from(r.obstacles)));
    v.push(Cell::F32(r.reward));
    v.extend(r.position_m.map(Cell::F32));
    v.extend([Cell::Bool(r.collided), Cell::Bool(r.success)]);
    match r.shadow_command {
        Some(c) => v.extend(c.to_array().map(|x| Cell::OptionalF32(Some(x)))),
        None => v.extend([Cell::OptionalF32(None); 6]),
    }
    v
}

/// One column's buffered values.
enum Buffer {
    Text(Vec<ByteArray>),
    I64(Vec<i64>),
    I32(Vec<i32>),
    F32(Vec<f32>),
    /// Present values and the definition level of every row (1 present, 0 missing).
    OptionalF32(Vec<f32>, Vec<i16>),
    Bool(Vec<bool>),
}

impl Buffer {
    fn new(kind: Kind) -> Self {
        match kind {
            Kind::Text => Buffer::Text(Vec::new()),
            Kind::U64 => Buffer::I64(Vec::new()),
            Kind::Unsigned(_) => Buffer::I32(Vec::new()),
            Kind::F32 => Buffer::F32(Vec::new()),
            Kind::OptionalF32 => Buffer::OptionalF32(Vec::new(), Vec::new()),
            Kind::Bool => Buffer::Bool(Vec::new()),
        }
    }

    fn push(&mut self, cell: Cell<'_>) {
        match (self, cell) {
            (Buffer::Text(v), Cell::Text(s)) => v.push(ByteArray::from(s)),
            // Parquet stores unsigned integers in the signed physical type, bit for bit.
            (Buffer::I64(v), Cell::U64(x)) => v.push(x as i64),
            (Buffer::I32(v), Cell::Unsigned(x)) => v.push(x as i32),
            (Buffer::F32(v), Cell::F32(x)) => v.push(x),
            (Buffer::OptionalF32(v, d), Cell::OptionalF32(x)) => {
                d.push(i16::from(x.is_some()));
                v.extend(x);
            }
            (Buffer::Bool(v), Cell::Bool(x)) => v.push(x),
            // `cells` and `columns` list the same types in the same order (SIL-095 checks
            // it), so no other pair is reached; were one, its column would come up a row
            // short and closing the row group would fail with an error.
            _ => {}
        }
    }

    fn clear(&mut self) {
        match self {
            Buffer::Text(v) => v.clear(),
            Buffer::I64(v) => v.clear(),
            Buffer::I32(v) => v.clear(),
            Buffer::F32(v) => v.clear(),
            Buffer::OptionalF32(v, d) => {
                v.clear();
                d.clear();
            }
            Buffer::Bool(v) => v.clear(),
        }
    }
}

/// A Parquet file of rows with fixed, typed columns, written a row group at a time.
pub struct ParquetTable<W: Write + Send> {
    writer: SerializedFileWriter<W>,
    buffers: Vec<Buffer>,
    rows: usize,
    path: PathBuf,
}

impl ParquetTable<File> {
    /// Creates `path` with these columns.
    pub fn create(path: &Path, cols: &[(String, Kind)]) -> Result<Self, SilError> {
        let file = File::create(path).map_err(|e| io(path, e))?;
        Self::new(file, path, cols)
    }
}

impl<W: Write + Send> ParquetTable<W> {
    /// Writes to `out` with these columns; `path` names it in errors.
    pub fn new(out: W, path: &Path, cols: &[(String, Kind)]) -> Result<Self, SilError> {
        let mut message = String::from("message telemetry {");
        for (name, kind) in cols {
            message.push_str(&kind.declaration(name));
        }
        message.push('}');
        let pq = |e| parquet_err(path, e);
        let schema = parquet::schema::parser::parse_message_type(&message).map_err(pq)?;
        let mut props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_created_by(format!("aeronav {}", env!("CARGO_PKG_VERSION")));
        for (name, kind) in cols {
            if matches!(kind, Kind::F32 | Kind::OptionalF32) {
                // Floats byte-stream split (each byte plane together) compress where their
                // dictionary would not: every score and position differs from the last.
                let col = ColumnPath::from(name.as_str());
                props = props
                    .set_column_dictionary_enabled(col.clone(), false)
                    .set_column_encoding(col, Encoding::BYTE_STREAM_SPLIT);
            }
        }
        let props = props.build();
        let writer =
            SerializedFileWriter::new(out, Arc::new(schema), Arc::new(props)).map_err(pq)?;
        Ok(ParquetTable {
            writer,
            buffers: cols.iter().map(|(_, k)| Buffer::new(*k)).collect(),
            rows: 0,
            path: path.to_path_buf(),
        })
    }

    /// Appends one row, its cells in column order.
    pub fn row(&mut self, cells: &[Cell<'_>]) -> Result<(), SilError> {
        for (b, c) in self.buffers.iter_mut().zip(cells) {
            b.push(*c);
        }
        self.rows += 1;
        if self.rows == ROW_GROUP_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), SilError> {
        if self.rows == 0 {
            return Ok(());
        }
        let path = self.path.clone();
        let pq = |e| parquet_err(&path, e);
        let mut group = self.writer.next_row_group().map_err(pq)?;
        for b in &mut self.buffers {
            let Some(mut col) = group.next_column().map_err(pq)? else {
                break;
            };
            match b {
                Buffer::Text(v) => col.typed::<ByteArrayType>().write_batch(v, None, None),
                Buffer::I64(v) => col.typed::<Int64Type>().write_batch(v, None, None),
                Buffer::I32(v) => col.typed::<Int32Type>().write_batch(v, None, None),
                Buffer::F32(v) => col.typed::<FloatType>().write_batch(v, None, None),
                Buffer::OptionalF32(v, d) => col.typed::<FloatType>().write_batch(v, Some(d), None),
                Buffer::Bool(v) => col.typed::<BoolType>().write_batch(v, None, None),
            }
            .map_err(pq)?;
            col.close().map_err(pq)?;
            b.clear();
        }
        group.close().map_err(pq)?;
        self.rows = 0;
        Ok(())
    }

    /// Writes the last row group and the footer.
    pub fn finish(mut self) -> Result<(), SilError> {
        self.flush()?;
        let path = self.path.clone();
        self.writer.close().map_err(|e| parquet_err(&path, e))?;
        Ok(())
    }
}

/// The SIL telemetry as Parquet: [`columns`], a row per cycle.
pub struct ParquetTelemetry<W: Write + Send>(ParquetTable<W>);

impl ParquetTelemetry<File> {
    /// Creates `path`.
    pub fn create(path: &Path) -> Result<Self, SilError> {
        ParquetTable::create(path, &columns()).map(ParquetTelemetry)
    }
}

impl<W: Write + Send> ParquetTelemetry<W> {
    /// Appends one episode's rows.
    pub fn episode(&mut self, method: &str, seed: u64, rows: &[CycleRow]) -> Result<(), SilError> {
        for r in rows {
            self.0.row(&cells(method, seed, r))?;
        }
        Ok(())
    }

    /// Writes the last row group and the footer.
    pub fn finish(self) -> Result<(), SilError> {
        self.0.finish()
    }
}

fn io(path: &Path, e: std::io::Error) -> SilError {
    SilError::Io {
        path: path.display().to_string(),
        source: e,
    }
}

fn parquet_err(path: &Path, e: parquet::errors::ParquetError) -> SilError {
    io(path, std::io::Error::other(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SIL-095 (unit part): the Parquet columns are the CSV header's, and every row's cells have
    /// its columns' types, with and without a shadow command.
    #[test]
    fn sil_095_columns_are_the_csv_header_and_cells_match_their_types() {
        let names: Vec<String> = columns().into_iter().map(|(n, _)| n).collect();
        let header = sim_harness::sil::telemetry::csv_header();
        assert_eq!(names, header.split(',').collect::<Vec<_>>());
        let mut row = CycleRow {
            cycle: 7,
            t_s: 0.35,
            mode: fsw::Mode::Nominal,
            source: 1,
            score: 1.5,
            channel_scores: [0.1, 0.2, 0.3, 0.4],
            tau: 9.3,
            latched: false,
            command: fsw::icd::ActuatorCommand::ZERO,
            policy_status: 0,
            mpc_status: 0,
            nav_valid: true,
            nav_error_m: 0.2,
            distance_m: 40.0,
            clearance_m: 3.0,
            fault_active: true,
            faulted: [true, false, false, false],
            obstacles: 12,
            reward: -1.0,
            position_m: [1.0, 2.0, 3.0],
            collided: false,
            success: false,
            shadow_command: None,
        };
        for shadow in [None, Some(fsw::icd::ActuatorCommand::ZERO)] {
            row.shadow_command = shadow;
            let cells = cells("ta-ppo", 3, &row);
            assert_eq!(cells.len(), names.len());
            for ((name, kind), cell) in columns().iter().zip(&cells) {
                let ok = matches!(
                    (kind, cell),
                    (Kind::Text, Cell::Text(_))
                        | (Kind::U64, Cell::U64(_))
                        | (Kind::Unsigned(_), Cell::Unsigned(_))
                        | (Kind::F32, Cell::F32(_))
                        | (Kind::OptionalF32, Cell::OptionalF32(_))
                        | (Kind::Bool, Cell::Bool(_))
                );
                assert!(ok, "{name}: {kind:?} against {cell:?}");
            }
        }
    }
}
