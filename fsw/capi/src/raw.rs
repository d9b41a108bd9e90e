//! Reading structs that C filled in (FSW-085).
//!
//! C can put any byte into a `bool` field (a `memcpy` from the bus, a hand-rolled encoder), and a
//! Rust `bool` that is neither 0 nor 1 is undefined behaviour the moment it is read. So the input
//! struct is copied byte-wise, every `bool` byte is normalized (non-zero reads as true), and only
//! then does it become a typed value. Every other field of the ICD inputs is an integer or a float,
//! for which any bit pattern is valid (floats are validated by the core's ports). Pointers need not
//! be aligned: C may hand us a packed buffer.

use core::mem::{size_of, MaybeUninit};
use core::ptr;

use fsw::icd::{CycleInputs, CYCLE_INPUTS_BOOL_OFFSETS};

/// Copies a C-filled `CycleInputs`, normalizing its `bool` bytes.
///
/// # Safety
/// `src` must be non-null and point to `size_of::<CycleInputs>()` readable bytes whose fields
/// (not necessarily its padding) are initialized; no alignment is required.
pub unsafe fn read_inputs(src: *const CycleInputs) -> CycleInputs {
    let mut buf = MaybeUninit::<CycleInputs>::uninit();
    let dst = buf.as_mut_ptr().cast::<u8>();
    // SAFETY: the caller guarantees `src` is readable for the struct's size; `dst` is a fresh
    // local of the same size; an untyped byte copy carries padding along without reading it as a
    // value, and has no alignment requirement.
    unsafe { ptr::copy_nonoverlapping(src.cast::<u8>(), dst, size_of::<CycleInputs>()) };
    for off in CYCLE_INPUTS_BOOL_OFFSETS {
        // SAFETY: `off` is a field offset inside the struct (from `offset_of!`), so `dst + off` is
        // in bounds, and that byte is a field the caller initialized; u8 has no alignment needs.
        unsafe {
            let b = dst.add(off);
            b.write(u8::from(b.read() != 0));
        }
    }
    // SAFETY: every field is now initialized with a valid value: bools are 0 or 1 (just written),
    // all other fields are integers or floats, for which every initialized bit pattern is valid.
    unsafe { buf.assume_init() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::offset_of;

    /// Pins the layout `CYCLE_INPUTS_BOOL_OFFSETS` was written against (the compile-time guard
    /// beside it in `fsw::icd` catches a new field; this catches a reordering).
    #[test]
    fn fsw_085_cycle_inputs_layout_is_pinned() {
        assert_eq!(size_of::<CycleInputs>(), 288);
    }

    /// FSW-085: a `bool` byte that is neither 0 nor 1 reads as true; other bytes pass unchanged.
    #[test]
    fn fsw_085_bool_bytes_are_normalized() {
        // Built field by field into zeroed bytes, as a C bus decoder might, with 0x02 and 0xff
        // in two bool fields.
        let mut bytes = [0u8; size_of::<CycleInputs>()];
        let put =
            |bytes: &mut [u8], off: usize, v: &[u8]| bytes[off..off + v.len()].copy_from_slice(v);
        put(
            &mut bytes,
            offset_of!(CycleInputs, time_us),
            &123_456u64.to_ne_bytes(),
        );
        put(
            &mut bytes,
            offset_of!(CycleInputs, scores.overall),
            &2.5f32.to_ne_bytes(),
        );
        put(
            &mut bytes,
            offset_of!(CycleInputs, controllers.policy_status),
            &[7],
        );
        bytes[offset_of!(CycleInputs, scores_fresh)] = 0x02;
        bytes[offset_of!(CycleInputs, nav.valid)] = 0xff;
        // An odd offset: the read must not assume alignment.
        let mut shifted = [0u8; size_of::<CycleInputs>() + 1];
        shifted[1..].copy_from_slice(&bytes);
        // SAFETY: `shifted[1..]` holds size_of::<CycleInputs>() initialized bytes.
        let got = unsafe { read_inputs(shifted[1..].as_ptr().cast::<CycleInputs>()) };
        let mut want = CycleInputs {
            time_us: 123_456,
            scores_fresh: true,
            ..CycleInputs::default()
        };
        want.scores.overall = 2.5;
        want.controllers.policy_status = 7;
        want.controllers.mpc_status = 0;
        want.nav.valid = true;
        assert_eq!(got, want);
    }
}
