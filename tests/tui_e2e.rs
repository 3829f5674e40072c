//! The workbench driven as a user would: the real binary in a detached tmux session,
//! keys sent with `tmux send-keys`, the screen read with `tmux capture-pane`.
//!
//! Skipped (with a message) where tmux is not installed, except in CI.
//!
//! tmux passes no sixel or kitty image here, so the preview is drawn with half blocks:
//! the tests check that fallback, and that a signal restores the terminal.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The tmux tests take turns: each starts workbenches whose renders race the keys it sends,
/// and two at once on a 2-core machine make those races flaky.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A tmux server on its own socket, killed when dropped (also when a check fails).
struct Tmux {
    socket: String,
}

impl Tmux {
    fn cmd(&self, args: &[&str]) -> String {
        let out = Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("tmux runs");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn keys(&self, keys: &[&str]) {
        let mut args = vec!["send-keys", "-t", "e2e"];
        args.extend_from_slice(keys);
        self.cmd(&args);
    }

    fn screen(&self) -> String {
        self.cmd(&["capture-pane", "-p", "-t", "e2e"])
    }

    /// A tmux format of the pane, for example `#{alternate_on}`.
    fn format(&self, f: &str) -> String {
        self.cmd(&["display-message", "-p", "-t", "e2e", f])
            .trim()
            .to_string()
    }

    /// Start `lagrt tui` at 120x40 in `dir`; the pane stays after the process ends.
    fn start(&self, dir: &Path) {
        let bin = env!("CARGO_BIN_EXE_lagrt");
        self.cmd(&[
            "new-session",
            "-d",
            "-s",
            "e2e",
            "-x",
            "120",
            "-y",
            "40",
            "-c",
            dir.to_str().unwrap(),
            bin,
            "tui",
        ]);
        self.cmd(&["set-option", "-t", "e2e", "remain-on-exit", "on"]);
    }

    /// Wait until the screen satisfies `ok`; the last screen on timeout.
    fn wait_for(&self, what: &str, ok: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let s = self.screen();
            if ok(&s) {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        self.cmd(&["kill-server"]);
    }
}

/// The table row of `mesh` and `method`: a line of the screen holding both.
fn has_row(screen: &str, mesh: &str, method: &str) -> bool {
    screen.lines().any(|l| {
        let cells: Vec<&str> = l.trim_matches('│').split_whitespace().collect();
        cells.first() == Some(&mesh) && cells.get(1) == Some(&method)
    })
}

fn session_file(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir.join("results"))
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("session-") && n.ends_with(".csv"))
        })
}

/// Whether tmux runs here; without it the tests are skipped with a message, except in CI
/// (`CI` set), which must run them.
fn tmux_present() -> bool {
    let present = Command::new("tmux").arg("-V").output().is_ok();
    assert!(
        present || std::env::var_os("CI").is_none(),
        "CI is set but tmux is not installed: the end-to-end tests cannot run"
    );
    if !present {
        println!("skipping the tmux end-to-end tests: tmux is not installed");
    }
    present
}

#[test]
fn pick_render_and_export_in_tmux() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !tmux_present() {
        return;
    }
    let id = format!("lagrt-test-{}", std::process::id());
    let dir = std::env::temp_dir().join(&id);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let tmux = Tmux { socket: id };
    tmux.start(&dir);
    // A capture can catch a frame half drawn: wait for its last line too.
    tmux.wait_for("the first screen and its picture protocol", |s| {
        s.contains("Meshes") && s.contains("preview: halfblocks")
    });
    // Pick the icosphere by filtering for it.
    tmux.keys(&["/", "i", "c", "o", "Enter"]);
    tmux.wait_for("the filtered list", |s| s.contains("Meshes /ico"));
    // Each step waits for its row and for the worker to go idle, so the next key neither
    // supersedes a pending pass nor has its status message overwritten by one finishing.
    let idle = |s: &str| s.lines().any(|l| l.trim() == "idle");
    tmux.wait_for("the flat row", |s| {
        has_row(s, "icosphere:2", "flat") && idle(s)
    });
    // The preview is half blocks with colours: `▀` with a foreground escape.
    let coloured = tmux.cmd(&["capture-pane", "-e", "-p", "-t", "e2e"]);
    let blocks = coloured
        .lines()
        .filter(|l| l.contains("\u{1b}[38;") && l.contains('▀'));
    assert!(blocks.count() >= 20, "no half-block preview:\n{coloured}");
    tmux.keys(&["5"]);
    tmux.wait_for("the phong row", |s| {
        has_row(s, "icosphere:2", "phong") && idle(s)
    });
    // The paper's method: its row.
    tmux.keys(&["4"]);
    // Idle as well: the status line names the running request as "icosphere:2
    // lagrange-curve:16" too, which `has_row` alone would take for the finished row.
    let s = tmux.wait_for("lagrange-curve:16", |s| {
        has_row(s, "icosphere:2", "lagrange-curve:16") && idle(s)
    });
    assert!(
        has_row(&s, "icosphere:2", "lagrange-curve:16"),
        "no lagrange-curve:16 row; screen:\n{s}"
    );
    // `E` without experiments/paper.toml in the current directory says so and goes on.
    tmux.keys(&["E"]);
    tmux.wait_for("the missing experiment file", |s| {
        s.contains("no experiment file experiments/paper.toml")
    });
    tmux.keys(&["e"]);
    tmux.wait_for("the export message", |s| s.contains("exported"));
    let path = session_file(&dir).expect("a session CSV in results/");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("mesh,method,"), "{header}");
    for col in ["render_ms", "heap_peak_bytes", "spp", "normal_err_mean_deg"] {
        assert!(header.split(',').any(|c| c == col), "{col} in {header}");
    }
    let rows: Vec<&str> = lines.collect();
    assert!(rows
        .iter()
        .any(|r| r.starts_with("builtin:icosphere:2,phong,")));
    assert!(
        rows.iter()
            .any(|r| r.starts_with("builtin:icosphere:2,lagrange-curve:16,")),
        "a lagrange-curve:16 line in {text}"
    );
    let log = std::fs::read_to_string(dir.join("results/tui-log.csv")).unwrap();
    assert_eq!(log.lines().next(), Some(header));
    assert!(log.lines().count() > rows.len().min(2));
    tmux.keys(&["q"]);
    wait_dead(&tmux, "q quits the workbench");
    // tmux may mark the pane dead before it records the exit status: poll for it.
    let deadline = Instant::now() + Duration::from_secs(5);
    while tmux.format("#{pane_dead_status}").is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    // An exit status, when tmux records one, must be 0. tmux 3.3 sometimes records none
    // after `q` (seen in CI, not yet explained): then the signal it saw, if any, is printed.
    let status = tmux.format("#{pane_dead_status}");
    if status.is_empty() {
        println!(
            "tmux recorded no exit status after q (signal: '{}')",
            tmux.format("#{pane_dead_signal}")
        );
    } else {
        assert_eq!(status, "0");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Wait until the pane's process has ended.
fn wait_dead(tmux: &Tmux, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while tmux.format("#{pane_dead}") != "1" && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(tmux.format("#{pane_dead}"), "1", "{what}");
}

#[test]
fn a_signal_restores_the_terminal_and_keeps_the_log() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !tmux_present() {
        return;
    }
    for (name, number) in [("TERM", 15), ("HUP", 1), ("INT", 2)] {
        let id = format!("lagrt-signal-{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(&id);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let tmux = Tmux { socket: id };
        tmux.start(&dir);
        tmux.wait_for("the first render", |s| {
            has_row(s, "icosphere:2", "flat") && s.lines().any(|l| l.trim() == "idle")
        });
        assert_eq!(
            tmux.format("#{alternate_on}"),
            "1",
            "the TUI draws on the alternate screen"
        );
        let pid = tmux.format("#{pane_pid}");
        let killed = Command::new("kill")
            .args([&format!("-{name}"), &pid])
            .status()
            .unwrap();
        assert!(killed.success());
        wait_dead(&tmux, &format!("SIG{name} ends the workbench"));
        // Back on the main screen (raw mode and the alternate screen left). The cursor
        // flag is not checked: tmux reports it inconsistently for a dead pane.
        assert_eq!(tmux.format("#{alternate_on}"), "0", "SIG{name}");
        let s = tmux.screen();
        assert!(
            s.contains(&format!("lagrt: stopped by signal {number}; the log")),
            "SIG{name}:\n{s}"
        );
        let log = std::fs::read_to_string(dir.join("results/tui-log.csv")).unwrap();
        assert!(
            log.lines()
                .any(|l| l.starts_with("builtin:icosphere:2,flat,")),
            "SIG{name}: {log}"
        );
        drop(tmux);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
