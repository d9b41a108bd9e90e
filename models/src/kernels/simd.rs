//! AVX2 where the CPU has it, chosen at run time, for the kernels' elementwise and row loops.
//!
//! The build targets baseline x86-64 (SSE2), so the compiler vectorizes those loops 4 lanes
//! wide; [`avx2_dispatch!`] compiles one function body twice, once as is and once with the
//! `avx2` target feature (8 lanes), and calls the second when the CPU reports AVX2. Both
//! versions run the same IEEE operations on every element in the same order: Rust never
//! contracts `a * b + c` into an FMA and never reassociates a float reduction, so a wider
//! vector changes how many elements run at once, not a bit of any result (KER-014 checks it
//! for every dispatched function, on [`without_avx2`]'s path against the default one).
//! `fma` is not enabled: it would change nothing here, and needing less keeps more CPUs on the
//! fast path.

use std::cell::Cell;
use std::sync::OnceLock;

thread_local! {
    static FORCE_BASELINE: Cell<bool> = const { Cell::new(false) };
}

/// Whether the dispatched kernels take their AVX2 version on this thread: the CPU has AVX2
/// (read once per process) and [`without_avx2`] is not in force.
#[inline]
pub fn avx2_in_use() -> bool {
    static HAS_AVX2: OnceLock<bool> = OnceLock::new();
    #[cfg(target_arch = "x86_64")]
    let has = *HAS_AVX2.get_or_init(|| std::is_x86_feature_detected!("avx2"));
    #[cfg(not(target_arch = "x86_64"))]
    let has = *HAS_AVX2.get_or_init(|| false);
    has && !FORCE_BASELINE.with(Cell::get)
}

/// Runs `f` with the dispatched kernels on their baseline version (this thread only; what the
/// bit-identity tests compare against). The previous setting is restored afterwards, also
/// when `f` unwinds.
pub fn without_avx2<T>(f: impl FnOnce() -> T) -> T {
    super::with_flag_set(&FORCE_BASELINE, f)
}

/// `fn name(args) -> ret { body }` compiled twice, baseline and `avx2`, the second taken when
/// [`avx2_in_use`]. Arguments are plain `ident: Type` (no patterns, no generics).
macro_rules! avx2_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn wide($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                if $crate::kernels::simd::avx2_in_use() {
                    // SAFETY: `avx2_in_use` is true only when the CPU reported AVX2.
                    return unsafe { wide($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use avx2_dispatch;
