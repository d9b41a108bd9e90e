//! C ABI of the flight core (being written).
#![no_std]
