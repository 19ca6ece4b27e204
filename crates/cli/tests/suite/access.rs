//! Who may connect to `cvol serve`, over real sockets on loopback: browser pages of foreign
//! origins are refused (403) and the host's own page and listed origins accepted, clients
//! without an Origin (the conformance suite, scripts) work; with a token required, upgrades
//! and page requests without it are refused and with it accepted.

use std::io::{Read, Write};
use std::time::Duration;

use client::HostProcess;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::{HeaderName, HeaderValue};

fn serve(extra: &[&str]) -> (tempfile::TempDir, HostProcess) {
    let dir = tempfile::tempdir().unwrap();
    let mut command = vec![env!("CARGO_BIN_EXE_cvol").to_string(), "serve".into()];
    command.extend(extra.iter().map(|a| a.to_string()));
    let host = HostProcess::start(&command, dir.path()).unwrap();
    (dir, host)
}

/// `ws://127.0.0.1:PORT/` of a host URL that may carry `/?token=`.
fn base(url: &str) -> String {
    format!("{}/", url.split('?').next().unwrap().trim_end_matches('/'))
}

fn port(url: &str) -> String {
    base(url).trim_end_matches('/').rsplit(':').next().unwrap().to_string()
}

/// Opens a WebSocket with these headers; Ok(()) once the host's first FileList arrived, or the
/// HTTP status of the refusal.
fn upgrade(url: &str, headers: &[(&str, &str)]) -> Result<(), u16> {
    let mut request = url.into_client_request().unwrap();
    for (name, value) in headers {
        let name = HeaderName::from_bytes(name.as_bytes()).unwrap();
        request.headers_mut().insert(name, HeaderValue::from_str(value).unwrap());
    }
    match tungstenite::connect(request) {
        Ok((mut socket, _)) => {
            let first = socket.read().unwrap();
            assert!(first.to_text().unwrap().contains("FileList"), "{first}");
            let _ = socket.close(None);
            Ok(())
        }
        Err(tungstenite::Error::Http(response)) => Err(response.status().as_u16()),
        Err(other) => panic!("{url}: {other}"),
    }
}

/// A plain GET: the status code and the response head.
fn get(url: &str, path: &str, headers: &[(&str, &str)]) -> (u16, String) {
    let address = base(url).trim_start_matches("ws://").trim_end_matches('/').to_string();
    let mut stream = std::net::TcpStream::connect(&address).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut request = format!("GET {path} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n");
    for (name, value) in headers {
        request.push_str(&format!("{name}: {value}\r\n"));
    }
    request.push_str("\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    let mut response = Vec::new();
    let _ = stream.read_to_end(&mut response);
    let text = String::from_utf8_lossy(&response).into_owned();
    let head = text.split("\r\n\r\n").next().unwrap().to_string();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, head)
}

#[test]
fn browser_pages_of_foreign_origins_are_refused() {
    let (_dir, host) = serve(&["--allow-origin", "http://localhost:3000"]);
    let url = host.url.clone();
    let port = port(&url);
    assert_eq!(upgrade(&url, &[]), Ok(()), "no Origin: not a browser");
    let own = format!("http://127.0.0.1:{port}");
    assert_eq!(upgrade(&url, &[("Origin", &own)]), Ok(()), "the host's own page");
    let localhost = format!("localhost:{port}");
    let own_by_name = format!("http://localhost:{port}");
    assert_eq!(upgrade(&url, &[("Host", &localhost), ("Origin", &own_by_name)]), Ok(()));
    assert_eq!(upgrade(&url, &[("Origin", "http://localhost:3000")]), Ok(()), "listed");
    assert_eq!(upgrade(&url, &[("Origin", "http://evil.example")]), Err(403));
    assert_eq!(upgrade(&url, &[("Origin", "http://localhost:3001")]), Err(403));
    // DNS rebinding: a foreign name that resolves to 127.0.0.1 is not the host's own page.
    let rebound_host = format!("evil.example:{port}");
    let rebound_origin = format!("http://evil.example:{port}");
    assert_eq!(upgrade(&url, &[("Host", &rebound_host), ("Origin", &rebound_origin)]), Err(403));
    // Refusals change nothing: the host goes on serving.
    assert_eq!(upgrade(&url, &[("Origin", &own)]), Ok(()));
    assert_eq!(get(&url, "/", &[]).0, 200, "on loopback without --require-token pages are open");
    host.stop().unwrap();
}

#[test]
fn with_a_token_required_only_clients_presenting_it_get_in() {
    let token = "6f1c0e3b9d2a47e58c1b0f7a3e9d2c41";
    let (_dir, host) = serve(&["--require-token", "--token", token]);
    let url = base(&host.url);
    assert_eq!(format!("{}/", host.url.split('/').take(3).collect::<Vec<_>>().join("/")), url);
    assert_eq!(host.url, format!("{url}?token={token}"), "the printed URL carries the token");
    assert_eq!(upgrade(&url, &[]), Err(403));
    assert_eq!(upgrade(&format!("{url}?token=wrong"), &[]), Err(403));
    assert_eq!(upgrade(&format!("{url}?token={token}"), &[]), Ok(()));
    let bearer = format!("Bearer {token}");
    assert_eq!(upgrade(&url, &[("Authorization", &bearer)]), Ok(()));
    let port = port(&url);
    let own = format!("http://127.0.0.1:{port}");
    assert_eq!(
        upgrade(&format!("{url}?token={token}"), &[("Origin", "http://evil.example")]),
        Err(403),
        "a token does not admit a foreign page"
    );
    assert_eq!(upgrade(&format!("{url}?token={token}"), &[("Origin", &own)]), Ok(()));

    assert_eq!(get(&url, "/", &[]).0, 403);
    assert_eq!(get(&url, "/app.js", &[]).0, 403);
    let (status, head) = get(&url, &format!("/?token={token}"), &[]);
    assert_eq!(status, 200);
    let cookie = head
        .lines()
        .find_map(|l| l.strip_prefix("Set-Cookie: "))
        .expect("the page sets the token's cookie")
        .split(';')
        .next()
        .unwrap()
        .to_string();
    assert!(cookie.ends_with(token) && cookie.starts_with("cvol-token-"), "{cookie}");
    assert!(head.contains("HttpOnly") && head.contains("SameSite=Strict"), "{head}");
    assert_eq!(
        get(&url, "/cvol/cvol-decode.wasm", &[("Cookie", &cookie)]).0,
        200,
        "the page's own requests"
    );
    assert_eq!(
        get(&url, "/cvol/cvol-decode.wasm", &[("Cookie", "cvol-token-6f1c0e3b=nope")]).0,
        403
    );
    assert_eq!(
        upgrade(&url, &[("Cookie", &cookie), ("Origin", &own)]),
        Ok(()),
        "the page's WebSocket"
    );
    host.stop().unwrap();
}

#[test]
fn a_required_token_is_generated_and_printed_when_none_is_given() {
    let (_dir, host) = serve(&["--require-token"]);
    let (url, token) = host.url.split_once("/?token=").expect("a tokenised URL");
    assert_eq!(token.len(), 32);
    assert!(token.chars().all(|c| c.is_ascii_hexdigit()));
    assert_eq!(upgrade(url, &[]), Err(403));
    assert_eq!(upgrade(&host.url, &[]), Ok(()));
    host.stop().unwrap();
}
