//! π_safe
