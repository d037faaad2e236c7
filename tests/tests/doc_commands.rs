//! The documentation's commands, run as tests, so that what a newcomer types is what works.
//!
//! Every tracked Markdown file is read with pulldown-cmark. Its code blocks must be fenced and
//! carry a language (`sh`, `toml`, `text`, ...): a command cannot hide in an untagged block.
//! Each `sh` block's commands are run with bash from the root of a scratch copy of the repository (a tree of
//! symlinks to the tracked files, `target/release` linked to the release build, which is also
//! first on `PATH`), one after the other, and each must exit 0, or with the status its trailing
//! comment names (`# refused, exit status 1`), and print every `prints "..."` its comment
//! quotes. A command must not write into the source tree (a new file in a directory that holds
//! tracked files; a new top-level directory must be one `.gitignore` covers), panic, or print
//! terminal colour codes into a pipe.
//!
//! The info string marks what cannot run here, and says why when it is skipped:
//!
//! | tag | the block's commands | here |
//! |---|---|---|
//! | `sh` | run, checked as above | run |
//! | `sh serve` | long-running (a standing daemon, a monitor): started together, must still run after a few seconds, then SIGINT, must end cleanly | run |
//! | `sh slow` | take minutes (builds, whole test suites, fuzzing) | skipped, unless `SPOOLBENCH_DOC_TAGS` names `slow` |
//! | `sh vcan` | need the kernel's SocketCAN `vcan0` (the VM stage of `tests/vm/` runs these paths) | skipped, unless `SPOOLBENCH_DOC_TAGS` names `vcan` |
//! | `sh can0` | need a real CAN interface (and root) | skipped |
//! | `sh root` | change the machine (apt-get) | skipped, unless `SPOOLBENCH_DOC_TAGS` names `root` |
//! | `sh bench` | talk to a bench the reader started (`bench.toml`) | skipped |
//! | `sh needs=PROG` | need a program this machine may lack | run when `PROG` is on `PATH`, else skipped |
//!
//! A table after `<!-- output-of: ARGS -->` must be, line for line, what `spoolbench ARGS`
//! prints before its first blank line; `<!-- output-of slow: ARGS -->` marks one that takes
//! minutes (skipped like a `sh slow` block).
//!
//! `doc_blocks_are_marked` (fast) checks the marking and that each file the docs promise holds
//! commands; `doc_commands_run` (ignored: two to three minutes, it runs the demo, a bench run and
//! the test plans) runs them, and `scripts/test.sh` runs it.

use std::collections::BTreeSet;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pulldown_cmark::{CodeBlockKind, Event, Options, Parser, Tag, TagEnd};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the workspace")
        .to_owned()
}

/// Languages a fenced block may have besides `sh`: none of them is run.
const OTHER_LANGUAGES: [&str; 6] = ["toml", "rust", "text", "json", "xml", "python"];
/// Tags of a `sh` block (see the module docs).
const TAGS: [&str; 7] = ["serve", "slow", "vcan", "can0", "root", "bench", "needs="];
/// How long a `serve` block's programs must keep running.
const SERVE_FOR: Duration = Duration::from_secs(4);
/// Longest a single documented command may take here.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(300);

/// One command of a block, with what its comment expects.
#[derive(Debug, Clone)]
struct Cmd {
    line: usize,
    text: String,
    status: i32,
    prints: Vec<String>,
}

#[derive(Debug, Clone)]
struct Block {
    file: String,
    line: usize,
    tags: Vec<String>,
    commands: Vec<Cmd>,
    /// `VAR=value` lines of the file so far, set before each command.
    prelude: Vec<String>,
}

#[derive(Debug, Clone)]
struct OutputCheck {
    file: String,
    line: usize,
    tags: Vec<String>,
    args: String,
    expected: Vec<String>,
}

#[derive(Debug, Default)]
struct Docs {
    blocks: Vec<Block>,
    outputs: Vec<OutputCheck>,
    /// Marking errors: untagged or indented blocks, unknown tags, `$` prompts.
    problems: Vec<String>,
}

fn tracked_files(root: &Path) -> Vec<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["ls-files", "-z"])
        .output()
        .expect("git runs");
    assert!(out.status.success(), "git ls-files failed");
    String::from_utf8(out.stdout)
        .expect("utf-8 paths")
        .split('\0')
        .filter(|s| !s.is_empty())
        .map(str::to_owned)
        .collect()
}

/// Splits a command line at its trailing ` # comment` (outside quotes).
fn split_comment(line: &str) -> (&str, &str) {
    let (mut single, mut double) = (false, false);
    let bytes = line.as_bytes();
    for (i, &b) in bytes.iter().enumerate() {
        match b {
            b'\'' if !double => single = !single,
            b'"' if !single => double = !double,
            b'#' if !single && !double && (i == 0 || bytes[i - 1].is_ascii_whitespace()) => {
                return (line[..i].trim_end(), line[i + 1..].trim());
            }
            _ => {}
        }
    }
    (line.trim_end(), "")
}

/// What a command's comment expects: `exit status N`, `prints "X"`.
fn expectations(comment: &str) -> (i32, Vec<String>) {
    let status = comment
        .split("exit status ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    let prints = comment
        .split("prints \"")
        .skip(1)
        .filter_map(|r| r.split('"').next())
        .map(str::to_owned)
        .collect();
    (status, prints)
}

fn parse_block(file: &str, line: usize, text: &str, problems: &mut Vec<String>) -> Vec<Cmd> {
    let mut out = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for (i, raw) in text.lines().enumerate() {
        let n = line + 1 + i;
        if raw.trim_start().starts_with("$ ") {
            problems.push(format!(
                "{file}:{n}: a `$ ` prompt: write the command alone (the block is `sh`)"
            ));
        }
        let (cmd, comment) = split_comment(raw);
        let (start, mut joined) = pending.take().unwrap_or((n, String::new()));
        if let Some(head) = cmd.strip_suffix('\\') {
            joined.push_str(head);
            joined.push(' ');
            pending = Some((start, joined));
            continue;
        }
        joined.push_str(cmd);
        let joined = joined.trim().to_owned();
        if joined.is_empty() {
            continue;
        }
        let (status, prints) = expectations(comment);
        out.push(Cmd {
            line: start,
            text: joined,
            status,
            prints,
        });
    }
    out
}

fn is_assignment(cmd: &str) -> bool {
    cmd.split_once('=').is_some_and(|(k, v)| {
        !k.is_empty()
            && k.chars().all(|c| c.is_ascii_uppercase() || c == '_')
            && !v.contains(char::is_whitespace)
    })
}

fn read_docs(root: &Path) -> Docs {
    let mut docs = Docs::default();
    for file in tracked_files(root)
        .into_iter()
        .filter(|f| f.ends_with(".md"))
    {
        let text = std::fs::read_to_string(root.join(&file)).expect("readable Markdown");
        let line_of = |offset: usize| text[..offset].matches('\n').count() + 1;
        let mut prelude = Vec::new();
        let mut current: Option<(usize, String, String)> = None;
        for (event, range) in Parser::new_ext(&text, Options::all()).into_offset_iter() {
            match event {
                Event::Start(Tag::CodeBlock(CodeBlockKind::Indented)) => {
                    docs.problems.push(format!(
                        "{file}:{}: an indented code block: fence it with a language (```sh, ```toml, ```text)",
                        line_of(range.start)
                    ));
                }
                Event::Start(Tag::CodeBlock(CodeBlockKind::Fenced(info))) => {
                    current = Some((line_of(range.start), info.to_string(), String::new()));
                }
                Event::Text(t) => {
                    if let Some((_, _, body)) = current.as_mut() {
                        body.push_str(&t);
                    }
                }
                Event::End(TagEnd::CodeBlock) => {
                    let Some((line, info, body)) = current.take() else {
                        continue;
                    };
                    let mut words = info.split_whitespace();
                    match words.next() {
                        None => docs.problems.push(format!(
                            "{file}:{line}: a code block without a language: mark it (```sh, ```text, ...)"
                        )),
                        Some("sh") => {
                            let tags: Vec<String> = words.map(str::to_owned).collect();
                            for t in &tags {
                                if !TAGS.iter().any(|k| t == k || (k.ends_with('=') && t.starts_with(k))) {
                                    docs.problems.push(format!(
                                        "{file}:{line}: unknown tag `{t}` (known: {})",
                                        TAGS.join(", ")
                                    ));
                                }
                            }
                            let commands = parse_block(&file, line, &body, &mut docs.problems);
                            docs.blocks.push(Block {
                                file: file.clone(),
                                line,
                                tags,
                                commands: commands.clone(),
                                prelude: prelude.clone(),
                            });
                            prelude.extend(
                                commands
                                    .iter()
                                    .filter(|c| is_assignment(&c.text))
                                    .map(|c| c.text.clone()),
                            );
                        }
                        Some(lang) if OTHER_LANGUAGES.contains(&lang) => {}
                        Some(lang) => docs.problems.push(format!(
                            "{file}:{line}: code block language `{lang}`: use sh for commands, or one of {}",
                            OTHER_LANGUAGES.join(", ")
                        )),
                    }
                }
                Event::Html(h) | Event::InlineHtml(h) => {
                    let Some((tags, args)) = h
                        .trim()
                        .strip_prefix("<!-- output-of")
                        .and_then(|r| r.trim_end().strip_suffix("-->"))
                        .and_then(|r| r.split_once(':'))
                    else {
                        continue;
                    };
                    let tags: Vec<String> = tags.split_whitespace().map(str::to_owned).collect();
                    if let Some(t) = tags.iter().find(|t| *t != "slow") {
                        docs.problems.push(format!(
                            "{file}:{}: unknown `output-of` tag `{t}` (known: slow)",
                            line_of(range.start)
                        ));
                    }
                    let after = text[range.end..].trim_start_matches('\n');
                    let expected: Vec<String> = after
                        .lines()
                        .take_while(|l| !l.trim().is_empty())
                        .map(str::to_owned)
                        .collect();
                    if expected.is_empty() {
                        docs.problems.push(format!(
                            "{file}:{}: `output-of` is not followed by the output",
                            line_of(range.start)
                        ));
                    }
                    docs.outputs.push(OutputCheck {
                        file: file.clone(),
                        line: line_of(range.start),
                        tags,
                        args: args.trim().to_owned(),
                        expected,
                    });
                }
                _ => {}
            }
        }
    }
    docs
}

#[test]
fn doc_blocks_are_marked() {
    let docs = read_docs(&workspace_root());
    assert!(
        docs.problems.is_empty(),
        "documentation blocks the doc test cannot judge:\n{}",
        docs.problems.join("\n")
    );
    // the files whose commands a newcomer types hold commands the harness finds, and some of
    // them run here (a parser that finds nothing, or marks everything skipped, passes nothing)
    for (f, some_run_here) in DOCUMENTED {
        let blocks: Vec<&Block> = docs.blocks.iter().filter(|b| b.file == f).collect();
        let commands: usize = blocks.iter().map(|b| b.commands.len()).sum();
        let run_here: usize = blocks
            .iter()
            .filter(|b| b.tags.iter().all(|t| t == "serve"))
            .map(|b| b.commands.len())
            .sum();
        assert!(
            commands > 0 && (run_here > 0 || !some_run_here),
            "{f}: {commands} commands found, {run_here} of them unmarked (run here)"
        );
    }
    assert!(!docs.outputs.is_empty(), "no output-of check in the docs");
}

/// The files whose commands must be found, and whether some of them must run here (those of
/// `docs/faults.md` talk to a bench or take minutes); the other Markdown files' are run too.
const DOCUMENTED: [(&str, bool); 6] = [
    ("README.md", true),
    ("can-protocol/README.md", true),
    ("dashboards/README.md", true),
    ("tests/plans/README.md", true),
    ("docs/reproduction.md", true),
    ("docs/faults.md", false),
];

/// Why a block (its tags) is not run here, or `None` when it is.
fn skip_reason(tags: &[String]) -> Option<String> {
    let asked = std::env::var("SPOOLBENCH_DOC_TAGS").unwrap_or_default();
    let asked: Vec<&str> = asked.split(',').map(str::trim).collect();
    for t in tags {
        let reason = match t.as_str() {
            "serve" => continue,
            "slow" => "takes minutes (SPOOLBENCH_DOC_TAGS=slow runs it)",
            "vcan" => "needs SocketCAN vcan0: the VM stage (tests/vm/) runs the bench on it",
            "can0" => "needs a real CAN interface and root",
            "root" => "changes the machine (SPOOLBENCH_DOC_TAGS=root runs it)",
            "bench" => "talks to a bench the reader started from their bench.toml",
            t if t.starts_with("needs=") => {
                let prog = &t["needs=".len()..];
                let found = Command::new("sh")
                    .args(["-c", &format!("command -v {prog}")])
                    .stdout(Stdio::null())
                    .status()
                    .is_ok_and(|s| s.success());
                if found {
                    continue;
                }
                return Some(format!("needs `{prog}`, not installed here"));
            }
            _ => "unknown tag",
        };
        if !asked.contains(&t.as_str()) || t == "can0" || t == "bench" {
            return Some(reason.to_owned());
        }
    }
    None
}

/// The scratch copy: real directories, a symlink per tracked file, the release build.
fn scratch_tree(root: &Path, release: &Path, files: &[String]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spoolbench-doc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for f in files {
        let dst = dir.join(f);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::os::unix::fs::symlink(root.join(f), &dst).unwrap();
    }
    std::fs::create_dir_all(dir.join("target")).unwrap();
    std::os::unix::fs::symlink(release, dir.join("target/release")).unwrap();
    dir
}

/// Every path under `dir`, relative, not following symlinks.
fn walk(dir: &Path) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            out.insert(p.strip_prefix(dir).unwrap().to_owned());
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(p);
            }
        }
    }
    out
}

/// What a command left in the scratch tree `dir` that it should not: files inside the source
/// tree, top-level directories git would show.
fn pollution(
    root: &Path,
    dir: &Path,
    tracked_dirs: &BTreeSet<PathBuf>,
    before: &BTreeSet<PathBuf>,
    after: &BTreeSet<PathBuf>,
) -> Vec<String> {
    let mut out = Vec::new();
    for p in after.difference(before) {
        let parent = p.parent().unwrap_or(Path::new(""));
        if parent.as_os_str().is_empty() {
            let ignored = Command::new("git")
                .arg("-C")
                .arg(root)
                .args(["check-ignore", "-q", "--no-index"])
                .arg(format!("{}/", p.display()))
                .status()
                .is_ok_and(|s| s.success());
            if dir.join(p).is_dir() && !ignored {
                out.push(format!(
                    "{}/ (a new top-level directory .gitignore does not cover)",
                    p.display()
                ));
            }
        } else if tracked_dirs.contains(parent) {
            out.push(format!("{} (inside the source tree)", p.display()));
        }
    }
    out
}

/// `cmd` in bash (pipefail) after `prelude`; `exec`: the command replaces the shell, so that a
/// signal to the child reaches it (serve blocks).
fn bash(dir: &Path, path_env: &str, prelude: &[String], cmd: &str, exec: bool) -> Command {
    let mut script = String::from("set -o pipefail\n");
    for p in prelude {
        script.push_str(p);
        script.push('\n');
    }
    if exec {
        script.push_str("exec ");
    }
    script.push_str(cmd);
    let mut c = Command::new("bash");
    c.arg("-c")
        .arg(script)
        .current_dir(dir)
        .env("PATH", path_env)
        .stdin(Stdio::null());
    c
}

/// Runs `cmd` to its end (or the timeout); returns (status, stdout + stderr).
fn run_to_end(mut c: Command) -> (Option<std::process::ExitStatus>, String) {
    let out_path =
        std::env::temp_dir().join(format!("spoolbench-doc-out-{}.txt", std::process::id()));
    let file = std::fs::File::create(&out_path).unwrap();
    c.stdout(file.try_clone().unwrap()).stderr(file);
    let mut child = c.spawn().expect("bash starts");
    let status = wait_or_kill(&mut child, COMMAND_TIMEOUT);
    let mut text = String::new();
    std::fs::File::open(&out_path)
        .unwrap()
        .read_to_string(&mut text)
        .unwrap_or_default();
    let _ = std::fs::remove_file(&out_path);
    (status, text)
}

/// Problems of one command's output whatever it is: a panic, colour codes in a pipe.
fn output_problems(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    if text.contains("panicked") {
        out.push("it panicked".to_owned());
    }
    if text.contains('\u{1b}') {
        out.push("it printed terminal colour codes into a pipe".to_owned());
    }
    out
}

fn tail(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(15)..].join("\n")
}

#[test]
#[ignore = "two to three minutes: scripts/test.sh runs it (cargo test -p tests --test doc_commands -- --ignored)"]
fn doc_commands_run() {
    let root = workspace_root();
    let release = daemon::launch::build_release_bins(&root).expect("release build");
    let files = tracked_files(&root);
    let tracked_dirs: BTreeSet<PathBuf> = files
        .iter()
        .filter_map(|f| Path::new(f).parent().map(Path::to_owned))
        .filter(|p| !p.as_os_str().is_empty())
        .flat_map(|p| p.ancestors().map(Path::to_owned).collect::<Vec<_>>())
        .filter(|p| !p.as_os_str().is_empty())
        .collect();
    let dir = scratch_tree(&root, &release, &files);
    let path_env = format!(
        "{}:{}",
        release.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let docs = read_docs(&root);
    assert!(docs.problems.is_empty(), "{}", docs.problems.join("\n"));
    let mut failures = Vec::new();
    let (mut ran, mut skipped) = (0, 0);
    for block in &docs.blocks {
        if let Some(why) = skip_reason(&block.tags) {
            skipped += block.commands.len();
            for c in &block.commands {
                println!("SKIP {}:{}: {} ({why})", block.file, c.line, c.text);
            }
            continue;
        }
        let before = walk(&dir);
        if block.tags.iter().any(|t| t == "serve") {
            failures.extend(serve(block, &dir, &path_env));
        } else {
            for c in &block.commands {
                if is_assignment(&c.text) {
                    continue;
                }
                println!("RUN  {}:{}: {}", block.file, c.line, c.text);
                let started = Instant::now();
                // the file's assignments so far, and this block's before the command
                let mut prelude = block.prelude.clone();
                prelude.extend(
                    block
                        .commands
                        .iter()
                        .take_while(|o| o.line < c.line)
                        .filter(|o| is_assignment(&o.text))
                        .map(|o| o.text.clone()),
                );
                let (status, text) = run_to_end(bash(&dir, &path_env, &prelude, &c.text, false));
                let mut problems = output_problems(&text);
                match status {
                    None => problems.push(format!("still running after {COMMAND_TIMEOUT:?}")),
                    Some(s) if s.code() != Some(c.status) => problems.push(format!(
                        "exit {s}, the docs say {}",
                        if c.status == 0 {
                            "nothing (so 0)".to_owned()
                        } else {
                            format!("exit status {}", c.status)
                        }
                    )),
                    Some(_) => {}
                }
                for p in &c.prints {
                    if !text.contains(p.as_str()) {
                        problems.push(format!("the docs say it prints {p:?}; it did not"));
                    }
                }
                println!("     {:.1} s", started.elapsed().as_secs_f64());
                if !problems.is_empty() {
                    failures.push(format!(
                        "{}:{}: `{}`: {}\n{}",
                        block.file,
                        c.line,
                        c.text,
                        problems.join("; "),
                        tail(&text)
                    ));
                }
                ran += 1;
            }
        }
        if block.tags.iter().any(|t| t == "serve") {
            ran += block.commands.len();
        }
        let after = walk(&dir);
        for p in pollution(&root, &dir, &tracked_dirs, &before, &after) {
            failures.push(format!(
                "{}:{}: a command wrote {p}",
                block.file, block.line
            ));
        }
    }
    for o in &docs.outputs {
        if let Some(why) = skip_reason(&o.tags) {
            skipped += 1;
            println!(
                "SKIP {}:{}: spoolbench {} (its output; {why})",
                o.file, o.line, o.args
            );
            continue;
        }
        println!(
            "RUN  {}:{}: spoolbench {} (its output)",
            o.file, o.line, o.args
        );
        let out = Command::new(release.join("spoolbench"))
            .args(o.args.split_whitespace())
            .current_dir(&dir)
            .output()
            .expect("spoolbench runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let printed: Vec<&str> = stdout
            .lines()
            .take_while(|l| !l.trim().is_empty())
            .collect();
        if !out.status.success() || printed != o.expected {
            failures.push(format!(
                "{}:{}: the text after `output-of: {}` is not what the command prints:\n--- docs\n{}\n--- spoolbench {}\n{}",
                o.file,
                o.line,
                o.args,
                o.expected.join("\n"),
                o.args,
                printed.join("\n")
            ));
        }
        ran += 1;
    }
    println!("documentation commands: {ran} run, {skipped} skipped (reasons above)");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        failures.is_empty(),
        "documented commands that do not work as written:\n\n{}",
        failures.join("\n\n")
    );
}

/// A `serve` block: its programs start together, must still run after [`SERVE_FOR`], and end
/// cleanly on SIGINT (exit 0 or the signal's default).
fn serve(block: &Block, dir: &Path, path_env: &str) -> Vec<String> {
    let mut children = Vec::new();
    for (i, c) in block.commands.iter().enumerate() {
        println!("SERVE {}:{}: {}", block.file, c.line, c.text);
        let log = dir.join(format!(".serve-{}-{i}.log", block.line));
        let f = std::fs::File::create(&log).unwrap();
        let mut cmd = bash(dir, path_env, &block.prelude, &c.text, true);
        cmd.stdout(f.try_clone().unwrap()).stderr(f);
        children.push((c, cmd.spawn().expect("bash starts"), log));
        // the programs of a block depend on each other in the order written
        std::thread::sleep(Duration::from_millis(300));
    }
    std::thread::sleep(SERVE_FOR);
    let mut failures = Vec::new();
    for (c, child, log) in &mut children {
        if let Some(s) = child.try_wait().unwrap() {
            let text = std::fs::read_to_string(&*log).unwrap_or_default();
            failures.push(format!(
                "{}:{}: `{}` ended ({s}) instead of serving:\n{}",
                block.file,
                c.line,
                c.text,
                tail(&text)
            ));
        }
    }
    for (c, mut child, log) in children {
        daemon::launch::signal_pid(child.id(), libc::SIGINT);
        let status = wait_or_kill(&mut child, Duration::from_secs(15));
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let _ = std::fs::remove_file(&log);
        let mut problems = output_problems(&text);
        use std::os::unix::process::ExitStatusExt as _;
        match status {
            None => problems.push("did not end within 15 s of SIGINT".to_owned()),
            Some(s) if s.success() || s.signal() == Some(libc::SIGINT) => {}
            Some(s) => problems.push(format!("ended with {s} on SIGINT")),
        }
        for p in &c.prints {
            if !text.contains(p.as_str()) {
                problems.push(format!("the docs say it prints {p:?}; it did not"));
            }
        }
        if !problems.is_empty() {
            failures.push(format!(
                "{}:{}: `{}`: {}\n{}",
                block.file,
                c.line,
                c.text,
                problems.join("; "),
                tail(&text)
            ));
        }
    }
    failures
}

/// The child's exit status within `timeout`, or `None` after killing it there.
fn wait_or_kill(
    child: &mut std::process::Child,
    timeout: Duration,
) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
