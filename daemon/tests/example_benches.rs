//! The bench TOMLs the README's walk-throughs show ("Attaching a CiA 408 valve", "Attaching a
//! CiA 401 I/O module"): each file under `examples/` loads, its profile is built (EDS loaded,
//! the PDO mapping checked against it), and the README shows it verbatim.

use std::path::{Path, PathBuf};

use can_protocol::profile::Profile;
use daemon::relay::any::AnyProfile;
use daemon::relay::DeviceProfile;
use daemon::BenchConfig;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ is inside the workspace")
        .to_owned()
}

#[test]
fn the_walk_throughs_bench_files_load_and_the_readme_shows_them_verbatim() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    for (file, profile, axes, heading) in [
        (
            "bench-cia408.toml",
            Profile::Cia408,
            1,
            "### Attaching a CiA 408 valve",
        ),
        (
            "bench-cia408-two-valves.toml",
            Profile::Cia408,
            2,
            "### Attaching a CiA 408 valve",
        ),
        (
            "bench-cia401.toml",
            Profile::Cia401,
            1,
            "### Attaching a CiA 401 I/O module",
        ),
    ] {
        let path = root().join("examples").join(file);
        let (cfg, text) = BenchConfig::load(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(cfg.device.profile, profile, "{file}");
        assert_eq!(cfg.transport, "socketcan:can0", "{file}");
        assert!(
            cfg.emulator.is_none(),
            "{file}: a real device has no emulator"
        );
        let p = AnyProfile::from_settings(&cfg.device, cfg.axis_count())
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(p.name(), profile.name());
        assert_eq!(p.axes().len(), axes, "{file}");
        let section = readme
            .split(heading)
            .nth(1)
            .unwrap_or_else(|| panic!("README has no {heading:?}"));
        let block = format!("```toml\n{text}```");
        assert!(
            section.contains(&block),
            "README's {heading:?} must show examples/{file} verbatim in a toml block"
        );
    }
}
