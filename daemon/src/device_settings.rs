//! `[device]` of the bench TOML: which profile the daemon drives the valve with (our own
//! frames, a CiA 408 valve, a CiA 401 I/O module), the CANopen node, its EDS, the scaling of 100 % and the master's
//! timeouts; validated once at load with errors naming the field, and turned into the
//! relay's profile (`crate::relay::any::AnyProfile`).

use std::path::{Path, PathBuf};

use can_protocol::profile::{Cia401Scaling, Cia408Scaling, DeviceProfile, Profile};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// `[device]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceSettings {
    /// `spoolbench` (default), `cia408` or `cia401`.
    pub profile: Profile,
    /// CANopen node id of the device, 1..=127 (the plant emulator's default, 32).
    pub node_id: u8,
    /// The device's EDS (CiA 306); relative to the bench file's directory. Absent: the shipped
    /// `canopen/eds/cia408_valve.eds` or `cia401_io.eds` (the emulator's).
    pub eds: Option<PathBuf>,
    /// What 100 % of the CiA 408 set-point and actual value is (pilot volts, metres).
    pub cia408: Cia408Scaling,
    /// CiA 401 channels and their calibrations (raw -> volts -> metres).
    pub cia401: Cia401Scaling,
    /// How long the device has to send its boot-up after the NMT reset, ms.
    pub boot_timeout_ms: u32,
    /// How long the device has to answer each SDO request, ms (a Python device under qemu
    /// TCG answers in 7-45 ms).
    pub sdo_timeout_ms: u32,
    /// The device's heartbeat period the master writes to 0x1017, ms.
    pub heartbeat_ms: u16,
    /// No heartbeat of the device for this long during a run: device lost, safe state, ms.
    pub heartbeat_timeout_ms: u16,
    /// The master's own heartbeat period (node `master_node_id`), ms; 0: none.
    pub master_heartbeat_ms: u16,
    /// The device's consumer time of the master's heartbeat (0x1016 sub 1), ms.
    pub master_heartbeat_timeout_ms: u16,
    /// The node id the master's heartbeat carries, 1..=127, not `node_id`.
    pub master_node_id: u8,
    /// The RPDO's event timer (0x1400 sub 5): the device's own watchdog on the master's
    /// commands, ms; 0: off.
    pub rpdo_timeout_ms: u16,
    /// Our profile: the valve sends ValvePressures on every this many Syncs only (cycles
    /// k % N == 0), 1..=1000; 1 (the default): every cycle. The pressures are auxiliary (the
    /// controllers use the position only): N = 2 brings a 2-axis run at 1 kHz from 52 % to
    /// 45 % of a real 1 Mbit/s bus (`spoolbench can budget --axes 2 --pressures-every 2`).
    /// The emulator a bench starts is told the same (`--pressures-every`), the run-start bus
    /// budget counts it, the relay expects a frame on those cycles only, and the run log
    /// records it (`pressures_every`).
    pub pressures_every: u32,
}

impl Default for DeviceSettings {
    fn default() -> Self {
        Self {
            profile: Profile::Spoolbench,
            node_id: plant_emulator::emulator::config::DEFAULT_NODE_ID,
            eds: None,
            cia408: Cia408Scaling::default(),
            cia401: Cia401Scaling::default(),
            boot_timeout_ms: 2_000,
            sdo_timeout_ms: 1_000,
            heartbeat_ms: 100,
            heartbeat_timeout_ms: 500,
            master_heartbeat_ms: 100,
            master_heartbeat_timeout_ms: 1_000,
            master_node_id: 127,
            rpdo_timeout_ms: 100,
            pressures_every: 1,
        }
    }
}

/// A `[device]` value that cannot be used: the dotted field and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}`: {problem}")]
pub struct DeviceSettingsError {
    pub field: &'static str,
    pub problem: String,
}

fn bad(field: &'static str, problem: impl Into<String>) -> DeviceSettingsError {
    DeviceSettingsError {
        field,
        problem: problem.into(),
    }
}

/// The device's EDS as loaded: its dictionary, the file's name and SHA-256 (for the run log).
#[derive(Debug, Clone)]
pub struct LoadedEds {
    pub od: canopen::ObjectDictionary,
    pub file: String,
    pub sha256_hex: String,
}

impl DeviceSettings {
    /// The profile with its scaling (the quantisation the offline simulation shares).
    pub fn scaling(&self) -> DeviceProfile {
        DeviceProfile {
            profile: self.profile,
            cia408: self.cia408,
            cia401: self.cia401,
        }
    }

    /// Checks every field the chosen profile uses (the EDS is read by [`Self::load_eds`]).
    pub fn validate(&self) -> Result<(), DeviceSettingsError> {
        use plant_emulator::emulator::config::MAX_PRESSURES_EVERY;
        if !(1..=MAX_PRESSURES_EVERY).contains(&self.pressures_every) {
            return Err(bad(
                "device.pressures_every",
                format!(
                    "{} is not within 1..={MAX_PRESSURES_EVERY} (Syncs per ValvePressures)",
                    self.pressures_every
                ),
            ));
        }
        if self.profile == Profile::Spoolbench {
            return Ok(());
        }
        if self.pressures_every != 1 {
            return Err(bad(
                "device.pressures_every",
                format!(
                    "{}: ValvePressures is a frame of the spoolbench profile, not of {}",
                    self.pressures_every, self.profile
                ),
            ));
        }
        self.scaling()
            .validate()
            .map_err(|e| bad(e.field, format!("{} must be {}", e.value, e.need)))?;
        for (field, id) in [
            ("device.node_id", self.node_id),
            ("device.master_node_id", self.master_node_id),
        ] {
            if !(1..=127).contains(&id) {
                return Err(bad(field, format!("{id} is no CANopen node id (1..=127)")));
            }
        }
        if self.master_node_id == self.node_id {
            return Err(bad(
                "device.master_node_id",
                format!("{} is the device's own node id", self.node_id),
            ));
        }
        for (field, v) in [
            ("device.boot_timeout_ms", u64::from(self.boot_timeout_ms)),
            ("device.sdo_timeout_ms", u64::from(self.sdo_timeout_ms)),
            ("device.heartbeat_ms", u64::from(self.heartbeat_ms)),
        ] {
            if v == 0 {
                return Err(bad(field, "must be > 0"));
            }
        }
        if self.heartbeat_timeout_ms <= self.heartbeat_ms {
            return Err(bad(
                "device.heartbeat_timeout_ms",
                format!(
                    "{} ms must exceed the device's heartbeat period heartbeat_ms = {} ms",
                    self.heartbeat_timeout_ms, self.heartbeat_ms
                ),
            ));
        }
        if self.master_heartbeat_ms > 0
            && self.master_heartbeat_timeout_ms <= self.master_heartbeat_ms
        {
            return Err(bad(
                "device.master_heartbeat_timeout_ms",
                format!(
                    "{} ms must exceed master_heartbeat_ms = {} ms",
                    self.master_heartbeat_timeout_ms, self.master_heartbeat_ms
                ),
            ));
        }
        Ok(())
    }

    /// Makes a relative `eds` relative to `base` (the bench file's directory).
    pub fn resolve_paths(&mut self, base: &Path) {
        if let Some(p) = self.eds.as_mut().filter(|p| p.is_relative()) {
            *p = base.join(&*p);
        }
    }

    /// The EDS `eds` names, or the shipped one of the profile (the CiA 408 valve's, the CiA 401
    /// module's); errors name the field and file.
    pub fn load_eds(&self) -> Result<LoadedEds, DeviceSettingsError> {
        let (file, text) = match &self.eds {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| {
                    bad("device.eds", format!("cannot read {}: {e}", path.display()))
                })?;
                (path.display().to_string(), text)
            }
            None => {
                let s = match self.profile {
                    Profile::Cia401 => canopen::shipped::CIA401_IO,
                    _ => canopen::shipped::CIA408_VALVE,
                };
                (
                    format!("canopen/eds/{} (shipped)", s.file),
                    s.text.to_owned(),
                )
            }
        };
        let od = canopen::eds::parse(&text, &file).map_err(|e| bad("device.eds", e.to_string()))?;
        let sha256_hex = Sha256::digest(text.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        Ok(LoadedEds {
            od,
            file,
            sha256_hex,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_our_protocol_and_valid() {
        let d = DeviceSettings::default();
        assert_eq!(d.profile, Profile::Spoolbench);
        d.validate().unwrap();
    }

    #[test]
    fn bad_fields_are_named() {
        let cia408 = DeviceSettings {
            profile: Profile::Cia408,
            ..DeviceSettings::default()
        };
        cia408.validate().unwrap();
        let cases: [(&str, DeviceSettings); 5] = [
            (
                "device.cia401.input_channel",
                DeviceSettings {
                    profile: Profile::Cia401,
                    cia401: can_protocol::profile::Cia401Scaling {
                        input_channel: 0,
                        ..Default::default()
                    },
                    ..cia408.clone()
                },
            ),
            (
                "device.node_id",
                DeviceSettings {
                    node_id: 0,
                    ..cia408.clone()
                },
            ),
            (
                "device.master_node_id",
                DeviceSettings {
                    master_node_id: cia408.node_id,
                    ..cia408.clone()
                },
            ),
            (
                "device.heartbeat_timeout_ms",
                DeviceSettings {
                    heartbeat_timeout_ms: 50,
                    ..cia408.clone()
                },
            ),
            (
                "device.sdo_timeout_ms",
                DeviceSettings {
                    sdo_timeout_ms: 0,
                    ..cia408.clone()
                },
            ),
        ];
        for (field, s) in cases {
            let e = s.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
        }
        let mut s = cia408.clone();
        s.cia408.set_point_100pct_v = -1.0;
        assert_eq!(
            s.validate().unwrap_err().field,
            "device.cia408.set_point_100pct_v"
        );
    }

    #[test]
    fn pressures_every_is_checked_by_field_and_ours_only() {
        for n in [1, 2, plant_emulator::emulator::config::MAX_PRESSURES_EVERY] {
            let s = DeviceSettings {
                pressures_every: n,
                ..DeviceSettings::default()
            };
            s.validate().unwrap();
        }
        for (profile, n) in [
            (Profile::Spoolbench, 0),
            (Profile::Spoolbench, 1001),
            (Profile::Spoolbench, u32::MAX),
            (Profile::Cia408, 2),
            (Profile::Cia401, 2),
        ] {
            let s = DeviceSettings {
                profile,
                pressures_every: n,
                ..DeviceSettings::default()
            };
            let e = s.validate().unwrap_err();
            assert_eq!(e.field, "device.pressures_every", "{profile} {n}: {e}");
            assert!(e.problem.contains(&n.to_string()), "{e}");
        }
    }

    #[test]
    fn pressures_every_lightens_the_run_start_budget() {
        use crate::orchestrate::{check_bus_load, run_budget};
        let every = |n| DeviceSettings {
            pressures_every: n,
            ..DeviceSettings::default()
        };
        let (one, two) = (
            run_budget(&every(1), 2, 1000.0).unwrap(),
            run_budget(&every(2), 2, 1000.0).unwrap(),
        );
        assert!(two.load < one.load);
        let limit = can_protocol::budget::MAX_PLANNED_LOAD;
        assert!(one.load > limit && two.load < limit);
        // both spools at 1 kHz on a real bus: refused with every cycle's pressures, accepted
        // with every 2nd
        check_bus_load("socketcan:can0", &every(1), 2, 1000.0, false).unwrap_err();
        check_bus_load("socketcan:can0", &every(2), 2, 1000.0, false).unwrap();
    }

    #[test]
    fn the_eds_is_loaded_with_its_digest_or_refused_by_field() {
        let shipped = DeviceSettings::default().load_eds().unwrap();
        assert!(
            shipped.file.contains("cia408_valve.eds"),
            "{}",
            shipped.file
        );
        let want = Sha256::digest(canopen::shipped::CIA408_VALVE.text.as_bytes());
        assert_eq!(shipped.sha256_hex.len(), 64);
        assert!(shipped.sha256_hex.starts_with(&format!("{:02x}", want[0])));
        let module = DeviceSettings {
            profile: Profile::Cia401,
            ..DeviceSettings::default()
        };
        assert!(module.load_eds().unwrap().file.contains("cia401_io.eds"));
        let missing = DeviceSettings {
            eds: Some(PathBuf::from("/nonexistent/valve.eds")),
            ..DeviceSettings::default()
        };
        let e = missing.load_eds().unwrap_err();
        assert_eq!(e.field, "device.eds");
        assert!(e.problem.contains("/nonexistent/valve.eds"), "{e}");
    }
}
