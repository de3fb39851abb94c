//! HTTP behaviour of the server, through `oneshot` on the router and through
//! a real port-0 socket.

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use http_body_util::BodyExt;
use lcx_proto::LandmarkComplex;
use lcx_proto::server_api::{ComplexSnapshot, Curve, ObservationAck};
use lcx_server::{Config, Server, app};
use serde_json::{Value, json};
use tower::ServiceExt;

fn open(dir: &tempfile::TempDir) -> Server {
    Server::open(&Config {
        db_path: dir.path().join("lcx.db"),
        ..Config::default()
    })
    .unwrap()
}

async fn send(server: &Server, req: Request<Body>) -> (StatusCode, Value) {
    let resp = app(server.state()).oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    let value = serde_json::from_slice(&bytes)
        .unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into()));
    (status, value)
}

fn post_raw(body: impl Into<Body>) -> Request<Body> {
    Request::post("/v1/observations")
        .header(header::CONTENT_TYPE, "application/json")
        .body(body.into())
        .unwrap()
}

fn post(body: Value) -> Request<Body> {
    post_raw(body.to_string())
}

fn get(uri: &str) -> Request<Body> {
    Request::get(uri).body(Body::empty()).unwrap()
}

async fn expect_refused(server: &Server, req: Request<Body>, status: StatusCode, needle: &str) {
    let (got, body) = send(server, req).await;
    assert_eq!(got, status, "body: {body}");
    let error = body["error"]
        .as_str()
        .unwrap_or_else(|| panic!("no JSON error body: {body}"));
    assert!(
        error.contains(needle),
        "error {error:?} should mention {needle:?}"
    );
    // Nothing was stored.
    let (_, complex) = send(server, get("/complex")).await;
    assert_eq!(
        complex["observations"], 0,
        "a refused request changed the complex"
    );
}

#[tokio::test]
async fn an_observation_is_merged_and_answered_with_counts_and_delta() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let (status, body) = send(
        &server,
        post(json!({"agent": 1, "batch": 0, "since": 0,
        "observations": [{"seq": 0, "landmarks": [7, 3, 5]}]})),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let ack: ObservationAck = serde_json::from_value(body.clone()).unwrap();
    assert_eq!(ack.accepted, 1);
    assert_eq!(<[u64; 3]>::from(ack.added), [3, 3, 1]);
    assert_eq!(body["added"], json!({"0": 3, "1": 3, "2": 1}));
    assert_eq!(ack.version, 7);
    let mut replica = LandmarkComplex::new();
    replica.apply_delta(&ack.update).unwrap();
    assert_eq!(replica.counts(), [3, 3, 1]);

    // A second agent gets what the first found plus its own.
    let (_, body) = send(
        &server,
        post(json!({"agent": 2, "since": 0,
        "observations": [{"seq": 0, "landmarks": [5, 8]}]})),
    )
    .await;
    let ack: ObservationAck = serde_json::from_value(body).unwrap();
    assert_eq!(<[u64; 3]>::from(ack.added), [1, 1, 0]);
    assert_eq!(ack.update.from, 0);
    assert_eq!(ack.update.simplices.len(), 9);

    let (_, snap) = send(&server, get("/complex")).await;
    let snap: ComplexSnapshot = serde_json::from_value(snap).unwrap();
    assert_eq!(snap.observations, 2);
    assert_eq!(<[u64; 3]>::from(snap.counts), [4, 4, 1]);
    let simplices = snap.simplices.unwrap();
    assert_eq!(
        simplices.d1,
        vec![vec![3, 5], vec![3, 7], vec![5, 7], vec![5, 8]]
    );
    assert_eq!(simplices.d2, vec![vec![3, 5, 7]]);
}

#[tokio::test]
async fn resending_an_observation_counts_it_once() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let batch = json!({"agent": 4, "observations": [{"seq": 10, "landmarks": [1, 2]}, {"seq": 11, "landmarks": [2, 3]}]});
    let (_, first) = send(&server, post(batch.clone())).await;
    assert_eq!(first["accepted"], 2);
    let (status, again) = send(&server, post(batch)).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(again["accepted"], 0);
    assert_eq!(again["duplicates"], 2);
    assert_eq!(again["added"], json!({"0": 0, "1": 0, "2": 0}));
    // Same seq from another agent is a different observation.
    let (_, other) = send(
        &server,
        post(json!({"agent": 5, "observations": [{"seq": 10, "landmarks": [1, 2]}]})),
    )
    .await;
    assert_eq!(other["accepted"], 1);
    let (_, curve) = send(&server, get("/complex/curve")).await;
    let curve: Curve = serde_json::from_value(curve).unwrap();
    assert_eq!(curve.observations, 3);
    assert_eq!(curve.counts, vec![[2, 1, 0], [3, 2, 0], [3, 2, 0]]);
    // The resend is a request too: communication counts it.
    assert_eq!(curve.requests, vec![1, 1, 3]);
    assert!(curve.bytes.windows(2).all(|w| w[0] <= w[1]) && curve.bytes[2] > curve.bytes[0]);
}

#[tokio::test]
async fn a_resend_with_other_landmarks_is_a_409_naming_both_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let first = json!({"agent": 5, "observations": [{"seq": 7, "landmarks": [1, 2]}]});
    let (status, _) = send(&server, post(first.clone())).await;
    assert_eq!(status, StatusCode::OK);
    // Another observation under the same seq, in a batch with a new one.
    let forged = json!({"agent": 5, "observations": [
        {"seq": 8, "landmarks": [40, 41]},
        {"seq": 7, "landmarks": [1, 3]}
    ]});
    let (status, body) = send(&server, post(forged)).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    let error = body["error"].as_str().unwrap();
    assert!(
        error.contains("seq 7") && error.contains("[1, 2]") && error.contains("[1, 3]"),
        "{error}"
    );
    // Nothing of that request was stored, seq 8 included.
    let (_, complex) = send(&server, get("/complex")).await;
    assert_eq!(complex["observations"], 1);
    assert_eq!(complex["counts"]["0"], 2);
    // An honest resend is still a duplicate, not a conflict.
    let (status, body) = send(&server, post(first)).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(body["duplicates"], 1);
    let (_, metrics) = send(&server, get("/metrics")).await;
    assert!(
        metrics
            .as_str()
            .unwrap()
            .contains("lcx_observations_conflict_total")
    );
}

#[tokio::test]
async fn delta_since_a_version_holds_only_later_changes() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    send(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [1, 2]}]})),
    )
    .await;
    send(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 1, "landmarks": [9]}]})),
    )
    .await;
    let (status, body) = send(&server, get("/complex?since=3")).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        body["update"],
        json!({"from": 3, "to": 4, "simplices": [[9]]})
    );
    assert!(body.get("simplices").is_none());
    let (status, body) = send(&server, get("/complex?since=99")).await;
    assert_eq!(status, StatusCode::CONFLICT);
    assert!(body["error"].as_str().unwrap().contains("resync"));
}

#[tokio::test]
async fn curve_is_served_as_csv_too() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let first =
        json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [1, 2, 3], "tick": 12}]});
    let second = json!({"agent": 1, "observations": [{"seq": 1, "landmarks": [3, 4]}]});
    send(&server, post(first.clone())).await;
    send(&server, post(second.clone())).await;
    // a tick past the stored range is refused, nothing stored
    let (status, _) = send(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 2, "landmarks": [5], "tick": u64::MAX}]})),
    )
    .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    let resp = app(server.state())
        .oneshot(get("/complex/curve?format=csv"))
        .await
        .unwrap();
    assert_eq!(
        resp.headers()[header::CONTENT_TYPE],
        "text/csv; charset=utf-8"
    );
    let text = resp.into_body().collect().await.unwrap().to_bytes();
    let (b1, b2) = (first.to_string().len(), second.to_string().len());
    assert_eq!(
        std::str::from_utf8(&text).unwrap(),
        format!(
            "observation,c0,c1,c2,requests,bytes,b0,b1,tick\n1,3,3,1,1,{b1},1,0,12\n2,4,4,1,2,{},1,0,\n",
            b1 + b2
        )
    );
    let (_, curve) = send(&server, get("/complex/curve")).await;
    assert_eq!(curve["ticks"], json!([12, null]));
    let (status, _) = send(&server, get("/complex/curve?format=xml")).await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
}

#[tokio::test]
async fn malformed_json_is_a_400() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    expect_refused(
        &server,
        post_raw("{\"agent\": 1, \"observations\": ["),
        StatusCode::BAD_REQUEST,
        "JSON",
    )
    .await;
    expect_refused(
        &server,
        post_raw("not json at all"),
        StatusCode::BAD_REQUEST,
        "JSON",
    )
    .await;
}

#[tokio::test]
async fn wrong_types_are_a_422() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    expect_refused(
        &server,
        post(json!({"agent": "one", "observations": [{"seq": 0, "landmarks": [1]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "agent",
    )
    .await;
}

#[tokio::test]
async fn unknown_fields_are_a_422() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    expect_refused(
        &server,
        post(json!({"agent": 1, "pose": [0, 0], "observations": [{"seq": 0, "landmarks": [1]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "unknown field",
    )
    .await;
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [1], "x": 1}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "unknown field",
    )
    .await;
}

#[tokio::test]
async fn a_body_over_the_size_limit_is_a_413() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let huge = format!(
        "{{\"agent\": 1, \"observations\": [{{\"seq\": 0, \"landmarks\": [{}1]}}]}}",
        "1,".repeat(600_000)
    );
    expect_refused(&server, post_raw(huge), StatusCode::PAYLOAD_TOO_LARGE, "").await;
}

#[tokio::test]
async fn too_many_landmarks_in_one_observation_is_a_422() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let ids: Vec<u32> = (0..25).collect();
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": ids}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "at most 24",
    )
    .await;
}

/// Observations of 24 new landmarks each (2,324 simplices apiece), `n` of them.
async fn fill(server: &Server, n: u32) {
    for k in 0..n {
        let ids: Vec<u32> = (k * 24..k * 24 + 24).collect();
        let (status, body) = send(
            server,
            post(json!({"agent": 1, "observations": [{"seq": k, "landmarks": ids}]})),
        )
        .await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
}

#[tokio::test]
async fn an_answer_carries_at_most_a_page_of_changes_and_says_there_is_more() {
    use lcx_proto::server_api::MAX_DELTA_SIMPLICES;
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    fill(&server, 8).await; // 18,592 simplices
    let total = 8 * 2324;
    // an agent at version 0 posting now gets one page and `more`
    let (status, ack) = send(
        &server,
        post(json!({"agent": 2, "since": 0, "observations": [{"seq": 0, "landmarks": [1]}]})),
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    let ack: ObservationAck = serde_json::from_value(ack).unwrap();
    assert_eq!(ack.update.simplices.len(), MAX_DELTA_SIMPLICES);
    assert!(ack.more);
    assert_eq!(ack.version, total);
    // and pulls the rest page by page
    let mut replica = LandmarkComplex::new();
    replica.apply_delta(&ack.update).unwrap();
    let mut pages = 1;
    loop {
        let (_, snap) = send(
            &server,
            get(&format!("/complex?since={}", replica.version())),
        )
        .await;
        let snap: ComplexSnapshot = serde_json::from_value(snap).unwrap();
        replica.apply_delta(&snap.update.unwrap()).unwrap();
        pages += 1;
        if !snap.more {
            break;
        }
    }
    assert_eq!((pages, replica.version()), (2, total));
    // `limit` makes pages smaller; out of range or without `since` it is refused
    let (_, snap) = send(&server, get("/complex?since=10&limit=100")).await;
    let snap: ComplexSnapshot = serde_json::from_value(snap).unwrap();
    let page = snap.update.unwrap();
    assert_eq!((page.from, page.to, snap.more), (10, 110, true));
    for bad in [
        "/complex?since=0&limit=0",
        "/complex?since=0&limit=16385",
        "/complex?limit=5",
    ] {
        let (status, body) = send(&server, get(bad)).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{bad}: {body}");
        assert!(body["error"].as_str().unwrap().contains("limit"), "{body}");
    }
}

#[tokio::test]
async fn too_many_observations_in_one_batch_is_a_422() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let obs: Vec<Value> = (0..1025)
        .map(|s| json!({"seq": s, "landmarks": [1]}))
        .collect();
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": obs})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "at most 1024",
    )
    .await;
}

#[tokio::test]
async fn ids_out_of_range_are_a_422() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [-1]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "invalid value",
    )
    .await;
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [3_000_000_000u64]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "out of range",
    )
    .await;
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [1e30]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "",
    )
    .await;
    expect_refused(
        &server,
        post(json!({"agent": u64::MAX, "observations": [{"seq": 0, "landmarks": [1]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "agent id",
    )
    .await;
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": u64::MAX, "landmarks": [1]}]})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "seq",
    )
    .await;
}

#[tokio::test]
async fn an_empty_batch_is_a_422() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    expect_refused(
        &server,
        post(json!({"agent": 1, "observations": []})),
        StatusCode::UNPROCESSABLE_ENTITY,
        "at least one",
    )
    .await;
}

#[tokio::test]
async fn a_missing_content_type_is_a_415() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let req = Request::post("/v1/observations")
        .body(Body::from("{}"))
        .unwrap();
    expect_refused(
        &server,
        req,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "Content-Type",
    )
    .await;
    let req = Request::post("/v1/observations")
        .header(header::CONTENT_TYPE, "text/plain")
        .body(Body::from("{}"))
        .unwrap();
    expect_refused(
        &server,
        req,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "Content-Type",
    )
    .await;
}

#[tokio::test]
async fn since_ahead_of_the_server_is_a_409() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    expect_refused(
        &server,
        post(json!({"agent": 1, "since": 5, "observations": [{"seq": 0, "landmarks": [1]}]})),
        StatusCode::CONFLICT,
        "resync",
    )
    .await;
}

#[tokio::test]
async fn bad_query_strings_and_unknown_routes_get_json_errors() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let (status, body) = send(&server, get("/complex?since=minus-one")).await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(body["error"].is_string());
    let (status, body) = send(&server, get("/complex?version=1")).await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert!(body["error"].as_str().unwrap().contains("unknown field"));
    let (status, body) = send(&server, get("/v2/nothing")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(body["error"].as_str().unwrap().contains("/v2/nothing"));
}

#[tokio::test]
async fn every_refusal_has_a_json_body_and_is_counted() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    // A route that exists, another method.
    let (status, body) = send(
        &server,
        Request::delete("/complex").body(Body::empty()).unwrap(),
    )
    .await;
    assert_eq!(status, StatusCode::METHOD_NOT_ALLOWED);
    assert!(body["error"].as_str().unwrap().contains("DELETE"), "{body}");
    // An oversized request target and oversized headers.
    let long = format!("/complex?since={}", "9".repeat(9000));
    let (status, body) = send(&server, get(&long)).await;
    assert_eq!(status, StatusCode::URI_TOO_LONG);
    assert!(body["error"].as_str().unwrap().contains("bytes"), "{body}");
    let big = Request::get("/healthz")
        .header("x-padding", "p".repeat(17 * 1024))
        .body(Body::empty())
        .unwrap();
    let (status, body) = send(&server, big).await;
    assert_eq!(status, StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE);
    assert!(body["error"].is_string(), "{body}");
    // Unrouted answers are counted like the others.
    send(&server, get("/v2/nothing")).await;
    let (_, metrics) = send(&server, get("/metrics")).await;
    let metrics = metrics.as_str().unwrap().to_owned();
    for status in ["404", "405", "414", "431"] {
        assert!(
            metrics.contains(&format!("route=\"unmatched\",status=\"{status}\"")),
            "no {status} counted:\n{metrics}"
        );
    }
}

#[tokio::test]
async fn media_types_are_case_insensitive_on_every_route() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    let with_type = |uri: &str, mime: &str, body: Value| {
        Request::post(uri)
            .header(header::CONTENT_TYPE, mime)
            .body(Body::from(body.to_string()))
            .unwrap()
    };
    let obs = json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [1, 2]}]});
    let plan = json!({"agent": 1, "visible": [1]});
    for mime in ["Application/JSON", "application/json; charset=UTF-8"] {
        let (status, body) = send(&server, with_type("/v1/observations", mime, obs.clone())).await;
        assert_eq!(status, StatusCode::OK, "{mime}: {body}");
        let (status, body) = send(&server, with_type("/v1/lcca/plan", mime, plan.clone())).await;
        assert_eq!(status, StatusCode::OK, "{mime}: {body}");
    }
    for uri in ["/v1/observations", "/v1/lcca/plan"] {
        let (status, body) = send(&server, with_type(uri, "text/plain", plan.clone())).await;
        assert_eq!(status, StatusCode::UNSUPPORTED_MEDIA_TYPE, "{uri}: {body}");
        assert!(body["error"].is_string());
    }
}

/// Posts one observation per landmark set, as agent 1 with seqs from `seq0`.
async fn observe(server: &Server, seq0: u64, views: &[&[u32]]) {
    for (i, ids) in views.iter().enumerate() {
        let (status, body) = send(
            server,
            post(json!({"agent": 1, "observations": [{"seq": seq0 + i as u64, "landmarks": ids}]})),
        )
        .await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
}

#[tokio::test]
async fn homology_reports_the_holes_of_the_map_and_survives_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    // Views around two obstacles: a ring of 4 landmarks seen pairwise (a hole),
    // and a separate ring of triangles (another hole, another piece).
    observe(&server, 0, &[&[1, 2], &[2, 3], &[3, 4], &[4, 1]]).await;
    observe(
        &server,
        10,
        &[
            &[10, 11, 12],
            &[11, 12, 13],
            &[12, 13, 14],
            &[13, 14, 15],
            &[14, 15, 10],
            &[15, 10, 11],
        ],
    )
    .await;
    let (status, h) = send(&server, get("/complex/homology")).await;
    assert_eq!(status, StatusCode::OK, "{h}");
    assert_eq!(
        (h["b0"].as_u64(), h["b1"].as_u64()),
        (Some(2), Some(2)),
        "{h}"
    );
    assert_eq!(h["observations"], 10);
    let (_, complex) = send(&server, get("/complex")).await;
    assert_eq!(h["version"], complex["version"]);
    let c = &complex["counts"];
    let euler = c["0"].as_i64().unwrap() - c["1"].as_i64().unwrap() + c["2"].as_i64().unwrap();
    assert_eq!(h["euler_characteristic"].as_i64(), Some(euler));
    // A view across the first ring fills its hole; one joining both makes one piece.
    observe(&server, 20, &[&[1, 2, 3, 4], &[4, 10]]).await;
    let (_, h) = send(&server, get("/complex/homology")).await;
    assert_eq!(
        (h["b0"].as_u64(), h["b1"].as_u64()),
        (Some(1), Some(1)),
        "{h}"
    );
    // The curve has the same numbers after each observation.
    let (_, curve) = send(&server, get("/complex/curve")).await;
    assert_eq!(curve["b0"], json!([1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2, 1]));
    assert_eq!(curve["b1"], json!([0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 1, 1]));
    let (_, metrics) = send(&server, get("/metrics")).await;
    let metrics = metrics.as_str().unwrap().to_owned();
    assert!(
        metrics.contains("lcx_complex_betti{dim=\"1\"} 1\n"),
        "{metrics}"
    );
    server.close().await.unwrap();
    // Rebuilt from the store: the same numbers and the same curve.
    let server = open(&dir);
    let (_, again) = send(&server, get("/complex/homology")).await;
    assert_eq!(
        (again["b0"].as_u64(), again["b1"].as_u64()),
        (Some(1), Some(1))
    );
    let (_, curve_again) = send(&server, get("/complex/curve")).await;
    assert_eq!(curve, curve_again);
}

#[tokio::test]
async fn a_server_without_homology_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::open(&Config {
        db_path: dir.path().join("lcx.db"),
        homology: false,
        ..Config::default()
    })
    .unwrap();
    observe(&server, 0, &[&[1, 2, 3]]).await;
    let (status, body) = send(&server, get("/complex/homology")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(
        body["error"].as_str().unwrap().contains("--no-homology"),
        "{body}"
    );
    let (_, curve) = send(&server, get("/complex/curve")).await;
    assert_eq!(curve["b1"], json!([]));
    assert_eq!(curve["counts"], json!([[3, 3, 1]]));
}

#[tokio::test]
async fn the_complex_is_rebuilt_identically_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let before = {
        let server = open(&dir);
        for seq in 0..20u64 {
            let ids: Vec<u64> = (seq..seq + 4).collect();
            send(
                &server,
                post(json!({"agent": seq % 3, "observations": [{"seq": seq, "landmarks": ids}]})),
            )
            .await;
        }
        let (_, snapshot) = send(&server, get("/complex")).await;
        let (_, delta) = send(&server, get("/complex?since=0")).await;
        let (_, curve) = send(&server, get("/complex/curve")).await;
        server.close().await.unwrap();
        (snapshot, delta, curve)
    };
    let server = open(&dir);
    let (_, snapshot) = send(&server, get("/complex")).await;
    let (_, delta) = send(&server, get("/complex?since=0")).await;
    let (_, curve) = send(&server, get("/complex/curve")).await;
    assert_eq!(
        before,
        (snapshot, delta, curve),
        "the restarted server must have the same complex, log and curve"
    );
}

#[tokio::test]
async fn healthz_and_metrics_report_the_complex() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    send(
        &server,
        post(json!({"agent": 1, "observations": [{"seq": 0, "landmarks": [1, 2, 3]}]})),
    )
    .await;
    let (status, health) = send(&server, get("/healthz")).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(health["status"], "ok");
    assert_eq!(health["observations"], 1);
    let (status, page) = send(&server, get("/metrics")).await;
    assert_eq!(status, StatusCode::OK);
    let page = page.as_str().unwrap().to_owned();
    assert!(
        page.contains("lcx_complex_simplices{dim=\"2\"} 1"),
        "{page}"
    );
    assert!(page.contains("lcx_complex_observations 1"), "{page}");
    assert!(page.contains("lcx_http_requests_total"), "{page}");
    assert!(
        page.contains("lcx_http_request_duration_seconds_bucket"),
        "{page}"
    );
}

#[tokio::test]
async fn a_real_socket_serves_concurrent_clients_and_shuts_down_gracefully() {
    let dir = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let config = Config {
        db_path: dir.path().join("lcx.db"),
        ..Config::default()
    };
    let server = tokio::spawn(lcx_server::run(listener, config.clone(), async {
        let _ = stop_rx.await;
    }));
    let client = reqwest::Client::new();
    let mut tasks = Vec::new();
    for agent in 0..8u64 {
        let client = client.clone();
        tasks.push(tokio::spawn(async move {
            for seq in 0..25u64 {
                let body = json!({"agent": agent, "observations": [{"seq": seq, "landmarks": [agent * 100 + seq, agent * 100 + seq + 1]}]});
                let resp = client.post(format!("http://{addr}/v1/observations")).json(&body).send().await.unwrap();
                assert_eq!(resp.status(), 200);
                let ack: ObservationAck = resp.json().await.unwrap();
                assert_eq!(ack.accepted, 1);
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let snap: ComplexSnapshot = client
        .get(format!("http://{addr}/complex"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(snap.observations, 200);
    stop_tx.send(()).unwrap();
    server.await.unwrap().unwrap();
    // The database was closed cleanly and holds everything.
    let reopened = Server::open(&config).unwrap();
    assert_eq!(reopened.state().global().complex.observations(), 200);
}

#[tokio::test]
async fn lcca_plans_route_each_robot_to_the_least_observed_landmark_of_its_cell() {
    let dir = tempfile::tempdir().unwrap();
    let server = open(&dir);
    // A chain 1-2-3-4-5-6; landmark 1 and 6 observed most.
    let chain = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [1, 2], [5, 6]];
    for (seq, pair) in chain.iter().enumerate() {
        send(
            &server,
            post(json!({"agent": 9, "observations": [{"seq": seq, "landmarks": pair}]})),
        )
        .await;
    }
    let plan = |agent: u64, visible: Vec<u32>| {
        Request::post("/v1/lcca/plan")
            .header(header::CONTENT_TYPE, "application/json")
            .body(Body::from(
                json!({"agent": agent, "visible": visible}).to_string(),
            ))
            .unwrap()
    };
    let (status, p0) = send(&server, plan(0, vec![1])).await;
    assert_eq!(status, StatusCode::OK, "{p0}");
    assert_eq!(
        p0["route"],
        json!([1, 2, 3, 4, 5, 6]),
        "alone, robot 0 owns the whole chain"
    );
    let (_, p1) = send(&server, plan(1, vec![6])).await;
    // Now the chain is split 1-2-3 | 4-5-6; robot 1's least observed is 4.
    assert_eq!(p1["goal"], 4);
    assert_eq!(p1["route"], json!([6, 5, 4]));
    assert_eq!(p1["cell_size"], 3);
    let (_, p0) = send(&server, plan(0, vec![1])).await;
    assert_eq!(p0["route"], json!([1, 2, 3]));
    let (status, err) = send(&server, plan(0, vec![u32::MAX])).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(err["error"].as_str().unwrap().contains("out of range"));
}

#[tokio::test]
async fn with_tokens_an_agent_posts_only_as_itself() {
    use lcx_common::tokens::Tokens;
    let dir = tempfile::tempdir().unwrap();
    let tokens = Tokens::generate([1, 2]).unwrap();
    let server = Server::open(&Config {
        db_path: dir.path().join("lcx.db"),
        tokens: Some(tokens.clone()),
        ..Config::default()
    })
    .unwrap();
    let batch =
        |agent: u64| json!({"agent": agent, "observations": [{"seq": 1, "landmarks": [4, 5]}]});
    let with = |body: Value, token: Option<&str>| {
        let mut req =
            Request::post("/v1/observations").header(header::CONTENT_TYPE, "application/json");
        if let Some(t) = token {
            req = req.header(header::AUTHORIZATION, t);
        }
        req.body(Body::from(body.to_string())).unwrap()
    };
    let t1 = format!("Bearer {}", tokens.get(1).unwrap());
    let refusals = [
        (
            with(batch(1), None),
            StatusCode::UNAUTHORIZED,
            "unauthorized",
        ),
        (
            with(batch(1), Some("Bearer 0000000000000000")),
            StatusCode::UNAUTHORIZED,
            "unauthorized",
        ),
        (
            with(batch(1), Some(tokens.get(1).unwrap())),
            StatusCode::UNAUTHORIZED,
            "unauthorized",
        ),
        (
            with(batch(2), Some(&t1)),
            StatusCode::FORBIDDEN,
            "wrong_agent",
        ),
        (
            with(batch(7), Some(&t1)),
            StatusCode::FORBIDDEN,
            "wrong_agent",
        ),
    ];
    for (req, status, code) in refusals {
        let (got, body) = send(&server, req).await;
        assert_eq!((got, body["code"].as_str()), (status, Some(code)), "{body}");
        assert!(body["error"].as_str().unwrap().contains("agent"), "{body}");
    }
    let (_, health) = send(&server, get("/healthz")).await;
    assert_eq!(health["observations"], 0, "nothing refused was stored");
    let (got, body) = send(&server, with(batch(1), Some(&t1))).await;
    assert_eq!(got, StatusCode::OK, "{body}");
    // LCCA plans are writes too (they change the plan state)
    let plan = |token: Option<&str>| {
        let mut req =
            Request::post("/v1/lcca/plan").header(header::CONTENT_TYPE, "application/json");
        if let Some(t) = token {
            req = req.header(header::AUTHORIZATION, t);
        }
        req.body(Body::from(json!({"agent": 1, "visible": [4]}).to_string()))
            .unwrap()
    };
    assert_eq!(send(&server, plan(None)).await.0, StatusCode::UNAUTHORIZED);
    assert_eq!(send(&server, plan(Some(&t1))).await.0, StatusCode::OK);
    // reads stay open
    let (got, complex) = send(&server, get("/complex")).await;
    assert_eq!(
        (got, complex["observations"].as_u64()),
        (StatusCode::OK, Some(1))
    );
}
