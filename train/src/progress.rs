//! How a long training job shows its progress without knowing who watches: the CLI draws bars,
//! a test or a batch job prints nothing.

/// Receives a job's progress. Every method takes `&self` (implementations use interior
/// mutability, as a progress bar does) so the job can report from the closures it hands to
/// parallel code.
pub trait Reporter: Sync {
    /// A phase of `total` units begins (`what`: "BC epochs", "timesteps", ...), `done` of them
    /// already done (a resumed run).
    fn phase(&self, what: &str, total: u64, done: u64);
    /// `by` more units of the phase are done; `message` is its latest figure (may be empty).
    fn advance(&self, by: u64, message: &str);
    /// The phase stands at `done` units.
    fn position(&self, done: u64, message: &str);
    /// The phase ended (finished or abandoned).
    fn end_phase(&self);
    /// A line for the run's log (printed above a bar, or plainly).
    fn line(&self, text: &str);
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Reporter for Silent {
    fn phase(&self, _: &str, _: u64, _: u64) {}
    fn advance(&self, _: u64, _: &str) {}
    fn position(&self, _: u64, _: &str) {}
    fn end_phase(&self) {}
    fn line(&self, _: &str) {}
}
