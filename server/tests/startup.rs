//! What the real binary does with the database it is given, before it
//! serves: one server per database file, an older file checked before it is
//! changed, a file it cannot write refused; in each refusal the exit status
//! is non-zero, the error names the file, and no address line is printed.

mod common;

use std::path::Path;

use common::{exchange, start_binary};
use rusqlite::Connection;

/// Posts one observation of `landmarks` as agent 0 with `seq`.
async fn post(addr: &str, seq: u64, landmarks: &[u32]) -> (u16, String) {
    let body = serde_json::json!({
        "agent": 0,
        "observations": [{"seq": seq, "landmarks": landmarks}],
    })
    .to_string();
    exchange(
        addr,
        "POST /v1/observations HTTP/1.1\r\ncontent-type: application/json",
        body.as_bytes(),
    )
    .await
}

/// A refusal's checks: non-zero exit, no address line, `needles` in stderr.
fn assert_refused(what: &str, exit: (std::process::ExitStatus, String, String), needles: &[&str]) {
    let (status, stdout, stderr) = exit;
    assert!(!status.success(), "{what}: exited {status}");
    assert!(
        !stdout.contains("listening on"),
        "{what}: announced an address: {stdout}"
    );
    assert!(!stderr.contains("panicked"), "{what}: {stderr}");
    for needle in needles {
        assert!(
            stderr.contains(needle),
            "{what}: {needle:?} not in\n{stderr}"
        );
    }
}

#[tokio::test]
async fn a_second_server_on_a_database_in_use_refuses_to_start_and_the_first_keeps_serving() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lcx.db");
    let first = start_binary(&db, &[]).serving();
    assert_eq!(post(&first.addr, 0, &[1, 2, 3]).await.0, 200);
    let alias = dir.path().join("alias.db");
    std::os::unix::fs::symlink(&db, &alias).unwrap();
    let dotted = dir.path().join(".").join("lcx.db");
    for name in [&db, &alias, &dotted] {
        let what = name.display().to_string();
        assert_refused(
            &what,
            start_binary(name, &[]).exited(),
            &[&what, "in use by another lcx-server"],
        );
    }
    // the first still serves what it stored
    let (status, health) = exchange(&first.addr, "GET /healthz HTTP/1.1", b"").await;
    assert_eq!(status, 200, "{health}");
    assert!(health.contains(r#""observations":1"#), "{health}");
    // a killed server's lock goes with it: the restart serves the same file
    first.kill();
    let again = start_binary(&db, &[]).serving();
    let (_, health) = exchange(&again.addr, "GET /healthz HTTP/1.1", b"").await;
    assert!(health.contains(r#""observations":1"#), "{health}");
    assert!(again.stop().success());
}

/// A schema-2 file (rows of up to 64 landmarks, ids up to 2^32-1 were
/// stored then) whose second row holds `landmarks`.
fn version_2_file(path: &Path, landmarks: &[u32]) {
    let conn = Connection::open(path).unwrap();
    conn.execute_batch(
        "PRAGMA journal_mode = WAL;
         CREATE TABLE observations (id INTEGER PRIMARY KEY, agent INTEGER NOT NULL, \
         seq INTEGER NOT NULL, landmarks BLOB NOT NULL, requests INTEGER NOT NULL, \
         bytes INTEGER NOT NULL, UNIQUE (agent, seq));
         CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
         INSERT INTO meta VALUES ('schema', '2');
         INSERT INTO observations (agent, seq, landmarks, requests, bytes)
         VALUES (1, 0, X'0300000009000000', 1, 80);",
    )
    .unwrap();
    let blob: Vec<u8> = landmarks.iter().flat_map(|id| id.to_le_bytes()).collect();
    conn.execute(
        "INSERT INTO observations (agent, seq, landmarks, requests, bytes) VALUES (4, 7, ?1, 2, 900)",
        [blob],
    )
    .unwrap();
}

/// The schema version and whether the `tick` column exists.
fn shape(path: &Path) -> (String, bool) {
    let conn = Connection::open(path).unwrap();
    let version = conn
        .query_row("SELECT value FROM meta WHERE key = 'schema'", [], |r| {
            r.get(0)
        })
        .unwrap();
    let tick = conn
        .query_row(
            "SELECT COUNT(*) > 0 FROM pragma_table_info('observations') WHERE name = 'tick'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    (version, tick)
}

#[tokio::test]
async fn an_older_database_with_rows_over_the_limits_is_refused_before_anything_changes() {
    let cases: [(&str, Vec<u32>, &str); 4] = [
        ("30 landmarks", (0..30).collect(), "this one holds 30"),
        ("64 landmarks", (0..64).collect(), "this one holds 64"),
        ("id 2^32-1", vec![5, u32::MAX], "4294967295 is out of range"),
        ("id 2^31", vec![1 << 31], "2147483648 is out of range"),
    ];
    for (what, landmarks, says) in cases {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("old.db");
        version_2_file(&db, &landmarks);
        let name = db.display().to_string();
        assert_refused(
            what,
            start_binary(&db, &[]).exited(),
            &[&name, "row 2 (agent 4, seq 7)", says, "left unchanged"],
        );
        assert_eq!(shape(&db), ("2".into(), false), "{what}: the file changed");
    }
    // within the limits, the same file is brought up to date and served
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("old.db");
    version_2_file(&db, &[7, 8, 9]);
    let server = start_binary(&db, &[]).serving();
    let (status, page) = exchange(&server.addr, "GET /observations HTTP/1.1", b"").await;
    assert_eq!(status, 200, "{page}");
    assert!(
        page.contains(r#"{"agent":4,"seq":7,"landmarks":[7,8,9]}"#),
        "{page}"
    );
    assert!(server.stop().success());
    assert_eq!(shape(&db), ("3".into(), true));
}

#[tokio::test]
async fn a_schema_version_that_is_not_a_number_is_refused_as_unreadable() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("odd.db");
    version_2_file(&db, &[1]);
    Connection::open(&db)
        .unwrap()
        .execute("UPDATE meta SET value = 'two' WHERE key = 'schema'", [])
        .unwrap();
    let exit = start_binary(&db, &[]).exited();
    assert!(!exit.2.contains("newer"), "{}", exit.2);
    assert_refused("schema 'two'", exit, &[r#""two" is not a number"#]);
}

#[tokio::test]
async fn a_database_the_server_cannot_write_is_refused_at_start_up() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lcx.db");
    let server = start_binary(&db, &[]).serving();
    assert!(server.stop().success());
    // another program holds the database's write lock (as root, the one
    // way to make a file unwritable to SQLite that needs no test hook)
    let holder = Connection::open(&db).unwrap();
    holder.execute_batch("BEGIN IMMEDIATE").unwrap();
    let name = db.display().to_string();
    assert_refused(
        "write lock held",
        start_binary(&db, &[]).exited(),
        &[&name, "cannot be written", "database is locked"],
    );
    holder.execute_batch("ROLLBACK").unwrap();
    drop(holder);
    assert!(start_binary(&db, &[]).serving().stop().success());
}

#[tokio::test]
async fn while_writes_fail_healthz_says_degraded_and_each_refusal_is_logged_once() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lcx.db");
    let server = start_binary(&db, &[]).serving();
    assert_eq!(post(&server.addr, 0, &[1, 2]).await.0, 200);
    let healthz = || exchange(&server.addr, "GET /healthz HTTP/1.1", b"");
    assert_eq!(healthz().await.0, 200);
    // the same failure a full disk gives the writer: its commit fails
    let holder = Connection::open(&db).unwrap();
    holder.execute_batch("BEGIN IMMEDIATE").unwrap();
    for seq in 1..=2 {
        let (status, body) = post(&server.addr, seq, &[3, 4]).await;
        assert_eq!(status, 503, "{body}");
        assert!(body.contains("nothing was acknowledged"), "{body}");
        let (status, health) = healthz().await;
        assert_eq!(status, 503, "{health}");
        assert!(health.contains(r#""status":"degraded""#), "{health}");
    }
    holder.execute_batch("ROLLBACK").unwrap();
    drop(holder);
    assert_eq!(post(&server.addr, 1, &[3, 4]).await.0, 200);
    let (status, health) = healthz().await;
    assert_eq!(status, 200, "{health}");
    assert!(health.contains(r#""status":"ok""#), "{health}");
    let log = server.log();
    let failures = log
        .lines()
        .filter(|l| l.contains("database is locked"))
        .count();
    assert_eq!(failures, 2, "one line per refused request:\n{log}");
    assert!(log.contains("/healthz answers degraded"), "{log}");
    assert!(server.stop().success());
}
