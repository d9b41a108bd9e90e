//! The command line's readers of files from outside, as a library so that the fuzz targets
//! (`fuzzing/`) reach them; everything else of the command line is the binary (src/main.rs).

pub mod config_file;
