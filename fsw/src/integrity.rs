//! Memory integrity of the core's own data (FSW-091..FSW-094): CRC-32C over the mode table, the
//! rate-group table and the configuration in force, checked again by the 1 Hz housekeeping scrub.
//!
//! A radiation upset flips a bit where the core keeps what it decides by. Two kinds of memory:
//!
//! - **The tables** ([`MODE_TABLE`](crate::modes::MODE_TABLE),
//!   [`RATE_GROUP_TABLE`](crate::rate_groups::RATE_GROUP_TABLE)) are program data (flash on a
//!   vehicle). Their CRCs are computed at compile time from the source tables; the scrub
//!   recomputes them over the statics the mode step and the scheduler read. The core cannot
//!   rewrite its own program image, so a mismatch is a memory fault that lasts until the
//!   program image is reloaded (a new [`FlightCore`](crate::FlightCore) reads the same
//!   statics, and would find the fault again).
//! - **The configuration** ([`CoreConfig`]) lives in RAM with a shadow copy and the CRC taken at
//!   init: three witnesses, so any one upset is outvoted and repaired at the next scrub
//!   ([`ConfigStore::scrub`]).
//!
//! A fault that cannot be repaired is presented to the mode table as inference unavailable
//! (InferenceFault: SafeHold, then MpcFallback), because the learned policy must not fly on a
//! trust assessment whose thresholds are unknown. The work per scrub is bounded: the tables and
//! the configuration are fixed-size (about 200 bytes together).
//!
//! The CRC is bitwise rather than table-driven: the data is small, and a 1 KiB lookup table would
//! be more memory for an upset to corrupt.

use crate::fdir::CoreConfig;
use crate::modes::TransitionRule;
use crate::rate_groups::RateGroupSpec;

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), the one CRC of the project (TFRecord
/// framing uses it too). Build with [`Crc32c::new`], feed, then [`Crc32c::finish`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crc32c(u32);

impl Crc32c {
    /// An empty CRC.
    pub const fn new() -> Self {
        Crc32c(!0)
    }

    /// Feeds `data`.
    pub const fn bytes(self, data: &[u8]) -> Self {
        let mut crc = self.0;
        let mut i = 0;
        while i < data.len() {
            crc ^= data[i] as u32;
            let mut bit = 0;
            while bit < 8 {
                crc = (crc >> 1) ^ (0x82F6_3B78 & (crc & 1).wrapping_neg());
                bit += 1;
            }
            i += 1;
        }
        Crc32c(crc)
    }

    /// Feeds one word, little-endian.
    pub const fn word(self, w: u32) -> Self {
        self.bytes(&w.to_le_bytes())
    }

    /// The CRC of everything fed.
    pub const fn finish(self) -> u32 {
        !self.0
    }
}

impl Default for Crc32c {
    fn default() -> Self {
        Self::new()
    }
}

/// CRC-32C of `data`.
pub const fn crc32c(data: &[u8]) -> u32 {
    Crc32c::new().bytes(data).finish()
}

/// CRC of a mode table: each row's (from, trigger, to) codes.
pub const fn mode_table_crc(table: &[TransitionRule]) -> u32 {
    let mut crc = Crc32c::new();
    let mut i = 0;
    while i < table.len() {
        let r = &table[i];
        crc = crc.bytes(&[r.from as u8, r.trigger as u8, r.to as u8]);
        i += 1;
    }
    crc.finish()
}

/// CRC of a rate-group table: each row's id, divider, offset and budget (the name is for logs
/// only and decides nothing).
pub const fn rate_table_crc(table: &[RateGroupSpec]) -> u32 {
    let mut crc = Crc32c::new();
    let mut i = 0;
    while i < table.len() {
        let g = &table[i];
        crc = crc
            .word(g.id as u32)
            .word(g.divider)
            .word(g.offset)
            .word(g.budget_us);
        i += 1;
    }
    crc.finish()
}

/// CRC of a configuration's word image ([`CoreConfig::to_words`]).
pub fn config_crc(cfg: &CoreConfig) -> u32 {
    cfg.to_words()
        .iter()
        .fold(Crc32c::new(), |c, w| c.word(*w))
        .finish()
}

/// The mode table's CRC, from the source table at compile time.
pub const MODE_TABLE_CRC: u32 = mode_table_crc(&crate::modes::TRANSITIONS);
/// The rate-group table's CRC, from the source table at compile time.
pub const RATE_TABLE_CRC: u32 = rate_table_crc(&crate::rate_groups::RATE_GROUPS);

/// A region of the core's memory the scrub covers.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Region {
    /// The mode transition table (program data).
    ModeTable = 0,
    /// The rate-group table (program data).
    RateGroupTable = 1,
    /// The configuration in force (RAM).
    Config = 2,
    /// The configuration's shadow copy (RAM).
    ConfigShadow = 3,
    /// The configuration's stored CRC (RAM).
    ConfigCrc = 4,
}

impl Region {
    /// Name as written in logs and docs.
    pub const fn name(self) -> &'static str {
        match self {
            Region::ModeTable => "mode table",
            Region::RateGroupTable => "rate-group table",
            Region::Config => "configuration",
            Region::ConfigShadow => "configuration shadow",
            Region::ConfigCrc => "configuration CRC",
        }
    }
}

/// What one check of a region found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ScrubFinding {
    /// Every witness agrees.
    Clean,
    /// `Region` disagreed with the other two witnesses and was rewritten from them.
    Repaired(Region),
    /// `Region` is corrupt and cannot be repaired by the core.
    Fault(Region),
}

/// Checks a program table against its compile-time CRC. `table` is read through
/// [`core::hint::black_box`] by the caller, so the check reads memory rather than constants.
pub const fn check_mode_table(table: &[TransitionRule]) -> ScrubFinding {
    if mode_table_crc(table) == MODE_TABLE_CRC {
        ScrubFinding::Clean
    } else {
        ScrubFinding::Fault(Region::ModeTable)
    }
}

/// Checks the rate-group table against its compile-time CRC (see [`check_mode_table`]).
pub const fn check_rate_table(table: &[RateGroupSpec]) -> ScrubFinding {
    if rate_table_crc(table) == RATE_TABLE_CRC {
        ScrubFinding::Clean
    } else {
        ScrubFinding::Fault(Region::RateGroupTable)
    }
}

/// The configuration in force, its shadow copy and the CRC taken when it was stored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfigStore {
    active: CoreConfig,
    shadow: CoreConfig,
    crc: u32,
}

impl ConfigStore {
    /// Stores a configuration (the caller validated it: [`crate::latch::LatchConfig::new`]).
    pub fn new(cfg: CoreConfig) -> Self {
        ConfigStore {
            active: cfg,
            shadow: cfg,
            crc: config_crc(&cfg),
        }
    }

    /// The configuration in force.
    pub fn active(&self) -> &CoreConfig {
        &self.active
    }

    /// Outvotes one corrupt witness of three (active, shadow, CRC) and rewrites it from the other
    /// two. Two witnesses corrupt at once is a fault: nothing is rewritten, and the caller keeps
    /// the learned policy grounded.
    pub fn scrub(&mut self) -> ScrubFinding {
        let active = config_crc(&self.active);
        let shadow = config_crc(&self.shadow);
        match (active == self.crc, shadow == self.crc) {
            (true, true) => ScrubFinding::Clean,
            (true, false) => {
                self.shadow = self.active;
                ScrubFinding::Repaired(Region::ConfigShadow)
            }
            (false, true) => {
                self.active = self.shadow;
                ScrubFinding::Repaired(Region::Config)
            }
            (false, false) if self.active.to_words() == self.shadow.to_words() => {
                self.crc = active;
                ScrubFinding::Repaired(Region::ConfigCrc)
            }
            (false, false) => ScrubFinding::Fault(Region::Config),
        }
    }

    /// Flips bit `bit % 32` of word `word % N` of `region`'s image, as an upset would (fault
    /// injection for tests and the SIL; a flight build never calls it), and says whether what is
    /// stored changed. A flip the image's decoding ignores (a spare bit of N's, M's or the
    /// deciding mask's word) changes nothing, as it would change nothing the core reads. Program
    /// tables are not writable from safe code: for them nothing happens and `false` is returned.
    pub fn flip_bit(&mut self, region: Region, word: usize, bit: u32) -> bool {
        let before = *self;
        let flip = |cfg: &CoreConfig| {
            let mut w = cfg.to_words();
            let i = word % w.len();
            w[i] ^= 1 << (bit % 32);
            CoreConfig::from_words(&w)
        };
        match region {
            Region::Config => self.active = flip(&self.active),
            Region::ConfigShadow => self.shadow = flip(&self.shadow),
            Region::ConfigCrc => self.crc ^= 1 << (bit % 32),
            Region::ModeTable | Region::RateGroupTable => {}
        }
        *self != before
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::modes::{MODE_TABLE, TRANSITIONS};
    use crate::rate_groups::{RATE_GROUPS, RATE_GROUP_TABLE};

    /// FSW-091: CRC-32C matches the catalogue's check value; the tables the core reads match the
    /// CRCs computed at compile time from their source.
    #[test]
    fn fsw_091_crc_reference_and_tables_clean() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
        assert_eq!(
            check_mode_table(core::hint::black_box(&MODE_TABLE)),
            ScrubFinding::Clean
        );
        assert_eq!(
            check_rate_table(core::hint::black_box(&RATE_GROUP_TABLE)),
            ScrubFinding::Clean
        );
    }

    /// FSW-091: a change of any field of any row is found: each mode-table field to another
    /// valid code, each rate-group id to another group, every bit of divider, offset and budget.
    #[test]
    fn fsw_091_every_table_bit_flip_is_found() {
        use crate::modes::{Mode, Trigger};
        for i in 0..TRANSITIONS.len() {
            let mut t = TRANSITIONS;
            // Another valid code in each field: the upsets that decode to a different row.
            t[i].to = if t[i].to == Mode::Nominal {
                Mode::SafeHold
            } else {
                Mode::Nominal
            };
            assert_eq!(check_mode_table(&t), ScrubFinding::Fault(Region::ModeTable));
            let mut t = TRANSITIONS;
            t[i].trigger = if t[i].trigger == Trigger::Recovered {
                Trigger::Escalate
            } else {
                Trigger::Recovered
            };
            assert_eq!(check_mode_table(&t), ScrubFinding::Fault(Region::ModeTable));
            let mut t = TRANSITIONS;
            t[i].from = if t[i].from == Mode::Passive {
                Mode::Boot
            } else {
                Mode::Passive
            };
            assert_eq!(check_mode_table(&t), ScrubFinding::Fault(Region::ModeTable));
        }
        for i in 0..RATE_GROUPS.len() {
            let mut t = RATE_GROUPS;
            t[i].id = RATE_GROUPS[(i + 1) % RATE_GROUPS.len()].id;
            assert_eq!(
                check_rate_table(&t),
                ScrubFinding::Fault(Region::RateGroupTable)
            );
            for bit in 0..32 {
                let mut t = RATE_GROUPS;
                t[i].budget_us ^= 1 << bit;
                assert_eq!(
                    check_rate_table(&t),
                    ScrubFinding::Fault(Region::RateGroupTable)
                );
                let mut t = RATE_GROUPS;
                t[i].divider ^= 1 << bit;
                assert_eq!(
                    check_rate_table(&t),
                    ScrubFinding::Fault(Region::RateGroupTable)
                );
                let mut t = RATE_GROUPS;
                t[i].offset ^= 1 << bit;
                assert_eq!(
                    check_rate_table(&t),
                    ScrubFinding::Fault(Region::RateGroupTable)
                );
            }
        }
    }

    /// FSW-092: one upset in any word and bit of any of the three witnesses is repaired by the
    /// next scrub, and the store then holds the configuration it was given.
    #[test]
    fn fsw_092_one_upset_anywhere_is_repaired() {
        let cfg = CoreConfig::default();
        let words = cfg.to_words().len();
        let mut effective = 0;
        for region in [Region::Config, Region::ConfigShadow, Region::ConfigCrc] {
            for word in 0..words {
                for bit in 0..32 {
                    let mut s = ConfigStore::new(cfg);
                    let changed = s.flip_bit(region, word, bit);
                    assert_eq!(changed, s != ConfigStore::new(cfg));
                    let found = s.scrub();
                    if changed {
                        effective += 1;
                        assert_eq!(
                            found,
                            ScrubFinding::Repaired(region),
                            "{region:?} {word} {bit}"
                        );
                    } else {
                        assert_eq!(found, ScrubFinding::Clean);
                    }
                    assert_eq!(s, ConfigStore::new(cfg));
                    assert_eq!(s.scrub(), ScrubFinding::Clean);
                }
            }
        }
        // Every bit of every word is meaningful except the flag words' spare bits.
        assert!(effective > 3 * 32 * (words - 2), "{effective}");
    }

    /// FSW-092: two witnesses upset differently is a fault, and nothing is rewritten.
    #[test]
    fn fsw_092_two_upsets_are_a_fault() {
        let cfg = CoreConfig::default();
        let mut s = ConfigStore::new(cfg);
        s.flip_bit(Region::Config, 0, 3);
        s.flip_bit(Region::ConfigShadow, 1, 7);
        let before = s;
        assert_eq!(s.scrub(), ScrubFinding::Fault(Region::Config));
        assert_eq!(s, before);
        assert!(!s.flip_bit(Region::ModeTable, 0, 0));
    }
}
