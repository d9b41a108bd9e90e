//! The CPU thread count, fixed once per process, and where candle's elementwise ops run.
//!
//! candle 0.11's `utils::get_num_threads()` returns `RAYON_NUM_THREADS` if it is set and otherwise
//! counts the physical cores by opening and parsing `/proc/cpuinfo`, on every call; its CPU
//! matmul asks it on every matmul. At one decision every 50 ms that was ~80 reads of
//! `/proc/cpuinfo` per decision, and the kernel's formatting of that file (`show_cpuinfo`,
//! `vsnprintf`) was 16 % of a SIL run's profile. Setting the variable once at start-up makes the
//! call an environment look-up.

/// Sets `RAYON_NUM_THREADS` to the thread count rayon would use anyway (the available
/// parallelism), unless the variable already holds a positive count, and returns the count in
/// force. rayon's pool is then the size it would have been, and candle's matmuls run on that
/// many threads instead of re-counting the physical cores per call. Results do not depend on
/// it: the kernels and gemm give the same bits on any thread count (KER tests).
///
/// Call it first thing in `main`, before any thread is started: it writes the process
/// environment, which is not safe while another thread may read it (`getenv` in libc).
/// Library code never calls it; a host process that does not either still runs correctly,
/// only slower (a flight executive sets the variable in its own environment instead).
pub fn pin_thread_count() -> usize {
    if let Some(n) = env_threads() {
        return n;
    }
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    n
}

/// The environment variable candle 0.11 reads, once, for the size of its elementwise pool.
pub const CANDLE_NUM_THREADS: &str = "CANDLE_NUM_THREADS";

/// Sets `CANDLE_NUM_THREADS=1` unless the variable is set: candle's large elementwise ops then
/// run on the calling thread instead of on a pool of their own.
///
/// Why: candle 0.11 runs them (`binary_map_vec_par`: residual adds, broadcast products,
/// backprop's gradient sums) on a barrier pool of `CANDLE_NUM_THREADS − 1` workers (default:
/// rayon's count) that spin 25,000 times after each op before they park, and that serialize
/// concurrent callers on one lock. Everything else here runs on rayon's threads (GEMMs, our
/// custom ops, the environments, a PPO minibatch's gradient shards), so on two cores the pool
/// spins on the core rayon needs and two shards evaluated side by side queue on its lock
/// (`aeronav train bench --method ta-ppo`, two shards: update 1.77–2.35 s with the pool,
/// 0.88–0.95 s without; docs/training.md). The variable sizes only that pool (candle's `candle_num_threads`; its
/// matmuls use rayon's count). An elementwise op computes every element alone, so where it
/// runs changes no bit.
///
/// Call it first thing in `main`, with [`pin_thread_count`] and for the same reason; library
/// code never calls it.
pub fn elementwise_on_caller() {
    if std::env::var_os(CANDLE_NUM_THREADS).is_none() {
        std::env::set_var(CANDLE_NUM_THREADS, "1");
    }
}

/// A positive thread count in `RAYON_NUM_THREADS`, the way rayon and candle read it.
fn env_threads() -> Option<usize> {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// KER-010: after pinning, candle's count is the pinned one, read from the environment.
    #[test]
    fn ker_010_pinned_thread_count_is_what_candle_reads() {
        let n = pin_thread_count();
        assert!(n >= 1);
        assert_eq!(env_threads(), Some(n));
        assert_eq!(candle_core::utils::get_num_threads(), n);
        // A second call keeps the count in force.
        assert_eq!(pin_thread_count(), n);
    }
}
