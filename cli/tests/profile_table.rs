//! The README's table of what each device profile costs the control is what `spoolbench sim`
//! computes: the command is marked in the README (`<!-- generated: spoolbench ... -->`); every
//! test run regenerates the case-3 rows at 2 kHz of every profile, `--ignored` the whole table.

use std::path::Path;
use std::process::Command;

const MARK: &str = "<!-- generated: spoolbench sim --profile all --rate 1000,2000 --delay 1 --case all --format markdown-rms";
const END: &str = "<!-- end generated -->";

/// The generated block of the README (between the marker line and the end marker).
fn readme_block() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md");
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text
        .find(MARK)
        .unwrap_or_else(|| panic!("{}: no line starting {MARK:?}", path.display()));
    let body = &text[start..];
    let body = &body[body.find('\n').unwrap() + 1..];
    let end = body.find(END).expect("end marker");
    body[..end].trim().to_owned()
}

fn sim(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .arg("sim")
        .args(args)
        .output()
        .expect("run spoolbench sim");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_readme_profile_table_rows_regenerate() {
    let block = readme_block();
    let out = sim(&[
        "--profile",
        "all",
        "--rate",
        "2000",
        "--delay",
        "1",
        "--case",
        "3",
        "--format",
        "markdown-rms",
    ]);
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.contains(" | 2000 | 1 | 3 |"))
        .collect();
    assert_eq!(rows.len(), 3, "{out}");
    for row in rows {
        assert!(
            block.lines().any(|l| l == row),
            "the README's table lacks the row the simulation gives:\n{row}\n(regenerate it with the marked command)"
        );
    }
    // the resolutions printed under the table are the profile's
    for line in out.lines().filter(|l| l.contains("pilot step")) {
        assert!(block.contains(line), "{line}");
    }
}

#[test]
#[ignore = "the whole table: 120 runs, minutes; cargo test --release -p cli --test profile_table -- --ignored"]
fn the_readme_profile_table_regenerates_in_full() {
    let args: Vec<&str> = MARK
        .trim_start_matches("<!-- generated: spoolbench sim ")
        .split_whitespace()
        .collect();
    let out = sim(&args);
    assert_eq!(out.trim(), readme_block());
}
