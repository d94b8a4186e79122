//! `restart_with_tuned_malloc` runs the program again in the same process with glibc's tunables set. The test
//! binary is that program here: each test starts it again on the ignored `child` test, which restarts itself
//! and reports its pid and `GLIBC_TUNABLES` before and after.
#![allow(clippy::unwrap_used)]
#![cfg(all(target_os = "linux", target_env = "gnu"))]

use std::process::Command;

use uwdepth_core::malloc::{Restart, TUNABLES_VAR, restart_with_tuned_malloc, tunables};

const CHILD_VAR: &str = "UWDEPTH_MALLOC_RESTART_CHILD";

#[test]
#[ignore = "started as a child process by the tests below"]
fn child() {
    if std::env::var_os(CHILD_VAR).is_none() {
        return;
    }
    let report = |when: &str| {
        let value = std::env::var(TUNABLES_VAR).unwrap_or_else(|_| "<unset>".into());
        println!("{when} pid={} tunables={value}", std::process::id());
    };
    report("start");
    match restart_with_tuned_malloc() {
        Restart::AlreadySet => report("kept"),
        other => println!("not restarted: {other:?}"),
    }
}

/// The child's output lines, run with `GLIBC_TUNABLES` set to `tunables` (or unset).
fn run_child(tunables: Option<&str>) -> Vec<String> {
    let mut command = Command::new(std::env::current_exe().unwrap());
    command.args(["child", "--exact", "--ignored", "--nocapture", "--test-threads", "1"]).env(CHILD_VAR, "1");
    match tunables {
        Some(value) => command.env(TUNABLES_VAR, value),
        None => command.env_remove(TUNABLES_VAR),
    };
    let out = command.output().unwrap();
    assert!(out.status.success(), "child failed: {}", String::from_utf8_lossy(&out.stderr));
    // libtest writes `test child ... ` before the test's first line.
    let marks = ["start ", "kept ", "not restarted"];
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| marks.iter().filter_map(|m| l.find(m)).min().map(|at| l[at..].to_owned()))
        .collect()
}

#[test]
fn a_process_without_the_variable_runs_again_in_place_with_it() {
    let lines = run_child(None);
    let pid = lines[0].split_whitespace().nth(1).unwrap().to_owned();
    assert_eq!(
        lines,
        [
            format!("start {pid} tunables=<unset>"),
            format!("start {pid} tunables={}", tunables()),
            format!("kept {pid} tunables={}", tunables()),
        ]
    );
}

#[test]
fn the_users_own_tunables_are_kept_and_nothing_restarts() {
    let own = "glibc.malloc.arena_max=2";
    let lines = run_child(Some(own));
    let pid = lines[0].split_whitespace().nth(1).unwrap().to_owned();
    assert_eq!(lines, [format!("start {pid} tunables={own}"), format!("kept {pid} tunables={own}")]);
}
