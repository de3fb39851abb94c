//! The proxy over real sockets: each fault against a counting upstream.

mod support;

use std::time::{Duration, Instant};

use lcx_faults::{Counters, MAX_BODY};
use support::{Proxy, Upstream, WITHIN, client, pooled_client};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Sends one raw request on a new connection and reads until the proxy
/// closes it: the bytes it answered, or the read error.
async fn raw_request(proxy: &Proxy) -> std::io::Result<Vec<u8>> {
    let mut stream = TcpStream::connect(proxy.addr).await?;
    stream
        .write_all(b"GET /raw HTTP/1.1\r\nhost: proxy\r\nconnection: close\r\n\r\n")
        .await?;
    let mut answer = Vec::new();
    tokio::time::timeout(WITHIN, stream.read_to_end(&mut answer))
        .await
        .expect("the proxy closed the connection in time")?;
    Ok(answer)
}

#[tokio::test]
async fn with_no_faults_requests_and_answers_pass_unchanged() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "none", 1).await;
    let client = pooled_client();
    for i in 0..20 {
        let body = format!("{{\"n\":{i}}}");
        let answer = client
            .post(format!("{}/v1/observations?agent={i}", proxy.url))
            .header("x-custom", format!("value-{i}"))
            .body(body.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(answer.status(), 201);
        let header = |name: &str| answer.headers()[name].to_str().unwrap().to_owned();
        assert_eq!(header("x-echo-method"), "POST");
        assert_eq!(header("x-echo-uri"), format!("/v1/observations?agent={i}"));
        assert_eq!(header("x-echo-custom"), format!("value-{i}"));
        assert_eq!(answer.text().await.unwrap(), body);
    }
    assert_eq!(upstream.hits(), 20);
    assert_eq!(
        proxy.faults.counters(),
        Counters {
            requests: 20,
            forwarded: 20,
            answered: 20,
            ..Counters::default()
        }
    );
}

#[tokio::test]
async fn drop_req_one_forwards_nothing_and_closes_without_an_answer() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "drop-req=1", 1).await;
    for _ in 0..5 {
        assert!(client().get(&proxy.url).send().await.is_err());
    }
    // a plain close: the client reads end of stream, no answer and no reset
    assert_eq!(raw_request(&proxy).await.unwrap(), b"");
    assert_eq!(upstream.hits(), 0);
    let c = proxy.faults.counters();
    assert_eq!((c.requests, c.dropped_requests, c.forwarded), (6, 6, 0));
}

#[tokio::test]
async fn drop_resp_one_forwards_and_throws_the_answer_away() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "drop-resp=1", 1).await;
    for _ in 0..5 {
        assert!(client().post(&proxy.url).body("x").send().await.is_err());
    }
    assert_eq!(raw_request(&proxy).await.unwrap(), b"");
    assert_eq!(upstream.hits(), 6);
    let c = proxy.faults.counters();
    assert_eq!(
        (c.forwarded, c.dropped_responses, c.answered),
        (6, 6, 0),
        "{c:?}"
    );
}

#[tokio::test]
async fn dup_one_sends_each_request_twice_and_answers_once() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "dup=1", 1).await;
    for i in 0..5 {
        let answer = client()
            .put(format!("{}/twice", proxy.url))
            .body(format!("body {i}"))
            .send()
            .await
            .unwrap();
        assert_eq!(answer.status(), 201);
        assert_eq!(answer.text().await.unwrap(), format!("body {i}"));
    }
    assert_eq!(upstream.hits(), 10);
    let c = proxy.faults.counters();
    assert_eq!((c.forwarded, c.duplicates, c.answered), (5, 5, 5));
}

#[tokio::test]
async fn reset_one_aborts_the_connection_with_a_reset_and_forwards_nothing() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "reset=1", 1).await;
    for _ in 0..5 {
        assert!(client().get(&proxy.url).send().await.is_err());
    }
    let error = raw_request(&proxy).await.unwrap_err();
    assert_eq!(error.kind(), std::io::ErrorKind::ConnectionReset, "{error}");
    assert_eq!(upstream.hits(), 0);
    let c = proxy.faults.counters();
    assert_eq!((c.requests, c.resets, c.forwarded), (6, 6, 0));
}

#[tokio::test]
async fn a_delay_is_waited_before_forwarding() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "delay=150ms,jitter=50ms", 1).await;
    let started = Instant::now();
    let answer = client().get(&proxy.url).send().await.unwrap();
    assert_eq!(answer.status(), 201);
    let took = started.elapsed();
    assert!(took >= Duration::from_millis(150), "{took:?}");
    let c = proxy.faults.counters();
    assert_eq!((c.delayed, c.answered), (1, 1));
}

/// Sends `n` requests one at a time; true where the client got an answer.
async fn pattern(proxy: &Proxy, n: usize) -> Vec<bool> {
    let mut got = Vec::with_capacity(n);
    for i in 0..n {
        let sent = client()
            .post(format!("{}/n/{i}", proxy.url))
            .body("x")
            .send()
            .await;
        got.push(sent.is_ok_and(|a| a.status() == 201));
    }
    got
}

#[tokio::test]
async fn a_fraction_drops_a_binomial_share_and_a_seed_repeats_the_pattern() {
    const N: usize = 200;
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "drop-req=0.3", 42).await;
    let first = pattern(&proxy, N).await;
    let dropped = first.iter().filter(|ok| !**ok).count();
    // mean 60, standard deviation 6.5: four of them either side
    assert!((34..=86).contains(&dropped), "{dropped} of {N} dropped");
    assert_eq!(upstream.hits(), N - dropped);
    let c = proxy.faults.counters();
    assert_eq!(c.dropped_requests as usize, dropped);
    assert_eq!(c.forwarded as usize, N - dropped);

    let again = Proxy::start(upstream.addr, "drop-req=0.3", 42).await;
    assert_eq!(
        pattern(&again, N).await,
        first,
        "the same seed, the same faults"
    );
}

#[tokio::test]
async fn mixed_faults_add_up_in_the_counters() {
    const N: usize = 200;
    let upstream = Upstream::start().await;
    let spec = "drop-req=0.15,drop-resp=0.15,reset=0.1,dup=0.2";
    let proxy = Proxy::start(upstream.addr, spec, 9).await;
    let answered = pattern(&proxy, N).await.iter().filter(|ok| **ok).count();
    let c = proxy.faults.counters();
    assert_eq!(c.requests as usize, N, "{c:?}");
    assert_eq!(c.requests, c.resets + c.dropped_requests + c.forwarded);
    assert_eq!(
        c.forwarded,
        c.dropped_responses + c.answered + c.upstream_errors
    );
    assert_eq!(c.upstream_errors, 0);
    assert_eq!(c.answered as usize, answered);
    assert_eq!(upstream.hits() as u64, c.forwarded + c.duplicates);
    for (what, count, p) in [
        ("resets", c.resets, 0.1),
        ("dropped requests", c.dropped_requests, 0.15 * 0.9),
        ("duplicates", c.duplicates, 0.2 * 0.9 * 0.85),
    ] {
        let (mean, sd) = (N as f64 * p, (N as f64 * p * (1.0 - p)).sqrt());
        assert!(
            (count as f64 - mean).abs() <= 4.0 * sd,
            "{what}: {count}, expected about {mean}"
        );
    }
}

#[tokio::test]
async fn an_answer_streams_through_as_it_arrives() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "none", 1).await;
    let mut answer = client()
        .get(format!("{}/stream", proxy.url))
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 200);
    // the upstream holds its second chunk until released: the first must
    // come through before the answer ends
    let first = tokio::time::timeout(WITHIN, answer.chunk())
        .await
        .expect("the first chunk came before the answer ended")
        .unwrap();
    assert_eq!(first.as_deref(), Some(&b"first\n"[..]));
    upstream.release.notify_one();
    let mut rest = Vec::new();
    while let Some(chunk) = answer.chunk().await.unwrap() {
        rest.extend_from_slice(&chunk);
    }
    assert_eq!(rest, b"second\n");
}

#[tokio::test]
async fn a_body_over_the_limit_is_answered_413_and_not_forwarded() {
    let upstream = Upstream::start().await;
    let proxy = Proxy::start(upstream.addr, "none", 1).await;
    let answer = client()
        .post(&proxy.url)
        .body(vec![b'x'; MAX_BODY + 1])
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 413);
    assert_eq!(upstream.hits(), 0);
    let answer = client()
        .post(&proxy.url)
        .body(vec![b'y'; MAX_BODY])
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), 201);
    assert_eq!(answer.bytes().await.unwrap().len(), MAX_BODY);
    let c = proxy.faults.counters();
    assert_eq!((c.requests, c.too_large, c.answered), (2, 1, 1));
}

#[tokio::test]
async fn an_upstream_that_is_not_there_is_answered_502() {
    let gone = {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        listener.local_addr().unwrap()
    };
    let proxy = Proxy::start(gone, "none", 1).await;
    let answer = client().get(&proxy.url).send().await.unwrap();
    assert_eq!(answer.status(), 502);
    assert_eq!(proxy.faults.counters().upstream_errors, 1);
}

#[tokio::test]
async fn run_returns_once_asked_to_stop_and_accepts_no_more() {
    let upstream = Upstream::start().await;
    let mut proxy = Proxy::start(upstream.addr, "none", 1).await;
    assert_eq!(
        pooled_client()
            .get(&proxy.url)
            .send()
            .await
            .unwrap()
            .status(),
        201
    );
    proxy.stop().await.unwrap();
    assert!(client().get(&proxy.url).send().await.is_err());
}
