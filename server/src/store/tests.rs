use super::*;

#[test]
fn observations_survive_reopening_in_commit_order_and_resends_are_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nested/lcx.db");
    let a = StoredObservation {
        agent: 1,
        seq: 0,
        landmarks: vec![3, 9],
        tick: Some(7),
        requests: 1,
        bytes: 80,
    };
    let b = StoredObservation {
        agent: 2,
        seq: 0,
        landmarks: vec![],
        tick: None,
        requests: 2,
        bytes: 150,
    };
    {
        let mut store = Store::open(&path).unwrap().0;
        assert_eq!(
            store.insert_group(&[a.clone(), b.clone()], &[2]).unwrap(),
            (vec![true, true], vec![None])
        );
        assert_eq!(
            store.insert_group(std::slice::from_ref(&a), &[1]).unwrap(),
            (vec![false], vec![None])
        );
        // The same (agent, seq) with other landmarks: that job stores
        // nothing, the next job of the group is stored.
        let other = StoredObservation {
            landmarks: vec![9],
            ..a.clone()
        };
        let c = StoredObservation {
            agent: 3,
            ..b.clone()
        };
        let d = StoredObservation {
            agent: 4,
            ..b.clone()
        };
        let (fresh, conflicts) = store
            .insert_group(&[c.clone(), other, d.clone()], &[2, 1])
            .unwrap();
        assert_eq!(fresh, vec![false, false, true]);
        assert_eq!(
            conflicts[0]
                .as_ref()
                .map(|c| (c.seq, c.stored.clone(), c.sent.clone())),
            Some((a.seq, a.landmarks.clone(), vec![9]))
        );
        assert_eq!(conflicts[1], None);
        store.close().unwrap();
    }
    let store = Store::open(&path).unwrap().0;
    let stored = store.load_all().unwrap();
    assert_eq!(stored[..2], [a, b]);
    assert_eq!(
        stored.len(),
        3,
        "the conflicting job's other row was rolled back"
    );
}

#[test]
fn a_reader_pages_the_committed_rows_while_the_writer_holds_the_database() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lcx.db");
    let mut store = Store::open(&path).unwrap().0;
    let rows: Vec<StoredObservation> = (0..5)
        .map(|seq| StoredObservation {
            agent: seq % 2,
            seq,
            landmarks: vec![seq as u32, 40],
            tick: Some(seq * 3),
            requests: 1,
            bytes: 10,
        })
        .collect();
    store.insert_group(&rows[..3], &[3]).unwrap();
    let reader = Reader::open(&path).unwrap();
    let first = reader.page(0, 2).unwrap();
    assert_eq!(
        first.iter().map(|(_, o)| o.clone()).collect::<Vec<_>>(),
        rows[..2]
    );
    // committed after the reader opened: the next page sees it
    store.insert_group(&rows[3..], &[2]).unwrap();
    let rest = reader.page(first[1].0, 10).unwrap();
    assert_eq!(
        rest.iter().map(|(_, o)| o.clone()).collect::<Vec<_>>(),
        rows[2..]
    );
    assert!(first[0].0 < first[1].0 && first[1].0 < rest[0].0);
    assert!(reader.page(rest[2].0, 10).unwrap().is_empty());
    store.close().unwrap();
    assert!(Reader::open(&dir.path().join("missing.db")).is_err());
}

#[test]
fn a_version_2_database_gains_the_tick_column_and_keeps_its_rows() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.db");
    {
        let conn = Connection::open(&path).unwrap();
        conn.execute_batch(
            "CREATE TABLE observations (id INTEGER PRIMARY KEY, agent INTEGER NOT NULL, \
             seq INTEGER NOT NULL, landmarks BLOB NOT NULL, requests INTEGER NOT NULL, \
             bytes INTEGER NOT NULL, UNIQUE (agent, seq));
             CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
             INSERT INTO meta VALUES ('schema', '2');
             INSERT INTO observations (agent, seq, landmarks, requests, bytes)
             VALUES (1, 0, X'0300000009000000', 1, 80);",
        )
        .unwrap();
    }
    let mut store = Store::open(&path).unwrap().0;
    let new = StoredObservation {
        agent: 1,
        seq: 1,
        landmarks: vec![4],
        tick: Some(12),
        requests: 2,
        bytes: 160,
    };
    store
        .insert_group(std::slice::from_ref(&new), &[1])
        .unwrap();
    store.close().unwrap();
    let store = Store::open(&path).unwrap().0;
    let rows = store.load_all().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(
        (rows[0].landmarks.clone(), rows[0].tick),
        (vec![3, 9], None)
    );
    assert_eq!(rows[1], new);
}

#[test]
fn a_database_from_a_newer_server_is_refused_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("new.db");
    Store::open(&path).unwrap().0.close().unwrap();
    Connection::open(&path)
        .unwrap()
        .execute("UPDATE meta SET value = '9' WHERE key = 'schema'", [])
        .unwrap();
    let err = Store::open(&path).err().expect("refused");
    assert!(err.to_string().contains("schema 9"), "{err}");
}

#[test]
fn a_second_store_on_the_same_file_is_refused_until_the_first_is_closed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lcx.db");
    let alias = dir.path().join("alias.db");
    let (first, _) = Store::open(&path).unwrap();
    std::os::unix::fs::symlink(&path, &alias).unwrap();
    let dotted = dir.path().join(".").join("lcx.db");
    for name in [&path, &alias, &dotted] {
        match Store::open(name) {
            Err(StoreError::InUse { lock }) => assert_eq!(lock, lock_path(&path)),
            other => panic!("{}: {:?}", name.display(), other.map(|_| ())),
        }
    }
    first.close().unwrap();
    Store::open(&alias).unwrap().0.close().unwrap();
}

/// A schema-2 file (before `tick`) holding `landmarks` as its second row.
fn version_2_file(path: &std::path::Path, landmarks: &[u32]) {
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
    let mut blob = Vec::new();
    encode_landmarks(landmarks, &mut blob);
    conn.execute(
        "INSERT INTO observations (agent, seq, landmarks, requests, bytes) VALUES (4, 7, ?1, 2, 900)",
        [blob],
    )
    .unwrap();
}

/// The schema version and whether `tick` exists, read without the server.
fn shape(path: &std::path::Path) -> (String, bool) {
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

#[test]
fn rows_over_the_current_limits_refuse_the_file_naming_the_row_and_change_nothing() {
    let too_many: Vec<u32> = (0..30).collect();
    let at_most: Vec<u32> = (0..64).collect();
    let cases: [(&str, Vec<u32>, &str); 5] = [
        (
            "30 landmarks",
            too_many,
            "at most 24 landmarks, this one holds 30",
        ),
        ("64 landmarks", at_most, "this one holds 64"),
        ("id 2^32-1", vec![5, u32::MAX], "4294967295 is out of range"),
        ("id 2^31", vec![1u32 << 31], "2147483648 is out of range"),
        ("unsorted", vec![9, 3], "not sorted and distinct"),
    ];
    for (what, landmarks, says) in cases {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.db");
        version_2_file(&path, &landmarks);
        let err = Store::open(&path)
            .err()
            .unwrap_or_else(|| panic!("{what}: opened"));
        assert!(matches!(err, StoreError::Refused(_)), "{what}: {err:?}");
        let text = lcx_proto::error_text(&err);
        assert!(text.contains("row 2 (agent 4, seq 7)"), "{what}: {text}");
        assert!(text.contains(says), "{what}: {text}");
        assert_eq!(
            shape(&path),
            ("2".into(), false),
            "{what}: the file changed"
        );
    }
}

#[test]
fn a_schema_version_that_is_not_a_number_is_unreadable_not_newer() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("odd.db");
    Store::open(&path).unwrap().0.close().unwrap();
    for found in ["three", "", "-1", "3.5"] {
        Connection::open(&path)
            .unwrap()
            .execute("UPDATE meta SET value = ?1 WHERE key = 'schema'", [found])
            .unwrap();
        let err = Store::open(&path).err().expect("refused");
        assert!(
            matches!(&err, StoreError::UnreadableSchema { found: f } if f == found),
            "{found:?}: {err}"
        );
        assert!(err.to_string().contains("not a number"), "{err}");
    }
}
