//! The EDS files that ship with the bench (`eds/`), compiled in, so that the emulator and the
//! tools find them wherever they run; a path given by the user replaces them.

use crate::eds::{self, EdsError};
use crate::od::ObjectDictionary;

/// One shipped EDS file: its name (as errors cite it) and text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShippedEds {
    /// File name under `canopen/eds/`.
    pub file: &'static str,
    /// Its text.
    pub text: &'static str,
}

impl ShippedEds {
    /// The dictionary (parsing cannot fail for the shipped files: `tests` checks each).
    pub fn load(&self) -> Result<ObjectDictionary, EdsError> {
        eds::parse(self.text, self.file)
    }
}

/// `eds/cia408_valve.eds`: the CiA 408 proportional valve the emulator presents.
pub const CIA408_VALVE: ShippedEds = ShippedEds {
    file: "cia408_valve.eds",
    text: include_str!("../eds/cia408_valve.eds"),
};

/// `eds/cia401_io.eds`: the CiA 401 I/O module the emulator presents.
pub const CIA401_IO: ShippedEds = ShippedEds {
    file: "cia401_io.eds",
    text: include_str!("../eds/cia401_io.eds"),
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_files_load_without_warnings() {
        for s in [CIA408_VALVE, CIA401_IO] {
            let od = s.load().unwrap_or_else(|e| panic!("{e}"));
            assert!(od.warnings.is_empty(), "{}: {:?}", s.file, od.warnings);
            // the SYNC counter overflow the emulator counts cycles with
            assert!(od.variable(0x1019, 0).is_some(), "{}", s.file);
        }
    }
}
