//! A headless Chromium driven over the DevTools protocol, for the tests and benchmarks of the
//! browser client: Debian's `/usr/bin/chromium` (nothing downloads a browser here), WebGL2 on
//! SwiftShader, remote debugging on loopback. It loads a page, evaluates expressions in it,
//! collects its console errors and takes screenshots; the process group goes when it drops.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{json, Value};
use tungstenite::{stream::MaybeTlsStream, Message, WebSocket};

use crate::{io, ClientError, Result};

/// Where Debian puts the browser; `CVOL_CHROMIUM` overrides it.
pub fn chromium_path() -> PathBuf {
    std::env::var_os("CVOL_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| "/usr/bin/chromium".into())
}

/// A running headless browser with one page.
pub struct Browser {
    child: Child,
    _profile: tempfile::TempDir,
    socket: WebSocket<MaybeTlsStream<TcpStream>>,
    next_id: u64,
    /// Console errors, uncaught exceptions and failed loads the page reported so far.
    pub errors: Vec<String>,
    /// Every console line, for a failing test's message.
    pub console: Vec<String>,
}

fn failed(what: impl Into<String>) -> ClientError {
    ClientError::Host(what.into())
}

fn parse(what: &str, error: impl std::error::Error + Send + Sync + 'static) -> ClientError {
    ClientError::Parse { what: what.into(), source: Box::new(error) }
}

fn http_get(port: u16, path: &str) -> Result<String> {
    let mut stream =
        TcpStream::connect(("127.0.0.1", port)).map_err(io("connecting to DevTools"))?;
    stream.set_read_timeout(Some(Duration::from_secs(10))).map_err(io("a timeout"))?;
    let request =
        format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).map_err(io("asking DevTools"))?;
    // DevTools keeps the connection open whatever the request says: read up to the length.
    let mut response = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        let read = stream.read(&mut chunk).map_err(io("reading DevTools' answer"))?;
        if read == 0 {
            break;
        }
        response.extend_from_slice(&chunk[..read]);
        let text = String::from_utf8_lossy(&response);
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let length = head.lines().find_map(|line| {
                let (key, value) = line.split_once(':')?;
                key.eq_ignore_ascii_case("content-length")
                    .then(|| value.trim().parse::<usize>().ok())?
            });
            if length.is_some_and(|length| body.len() >= length) {
                return Ok(body.to_string());
            }
        }
    }
    let text = String::from_utf8_lossy(&response);
    text.split_once("\r\n\r\n")
        .map(|(_, body)| body.to_string())
        .ok_or_else(|| failed("DevTools answered without a body"))
}

impl Browser {
    /// Starts the browser on `about:blank` with a fresh profile.
    pub fn launch() -> Result<Browser> {
        let profile = tempfile::Builder::new()
            .prefix("cvol-chromium-")
            .tempdir()
            .map_err(io("creating a browser profile"))?;
        let program = chromium_path();
        let child = Command::new(&program)
            .args([
                "--headless=new",
                "--no-sandbox",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--window-size=1280,900",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            // Its own process group, so that its helpers go with it.
            .process_group(0)
            .spawn()
            .map_err(io(format!("starting {}", program.display())))?;
        let mut browser_child = BrowserChild(Some(child));
        let port_file = profile.path().join("DevToolsActivePort");
        let deadline = Instant::now() + Duration::from_secs(30);
        let port: u16 = loop {
            if let Ok(text) = std::fs::read_to_string(&port_file) {
                if let Some(port) = text.lines().next().and_then(|l| l.trim().parse().ok()) {
                    break port;
                }
            }
            if Instant::now() > deadline {
                return Err(failed(format!(
                    "{} opened no DevTools port in 30 s",
                    program.display()
                )));
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let targets: Value = serde_json::from_str(&http_get(port, "/json/list")?)
            .map_err(|error| parse("DevTools' target list", error))?;
        let page = targets
            .as_array()
            .and_then(|list| list.iter().find(|t| t["type"] == "page"))
            .and_then(|t| t["webSocketDebuggerUrl"].as_str())
            .ok_or_else(|| failed("the browser has no page"))?
            .to_string();
        let (socket, _) = tungstenite::connect(page.as_str())
            .map_err(|source| ClientError::Connect { url: page.clone(), source })?;
        if let MaybeTlsStream::Plain(stream) = socket.get_ref() {
            stream.set_read_timeout(Some(Duration::from_secs(60))).map_err(io("a timeout"))?;
        }
        let mut browser = Browser {
            child: browser_child.0.take().expect("started"),
            _profile: profile,
            socket,
            next_id: 0,
            errors: Vec::new(),
            console: Vec::new(),
        };
        browser.call("Runtime.enable", json!({}))?;
        browser.call("Log.enable", json!({}))?;
        browser.call("Page.enable", json!({}))?;
        Ok(browser)
    }

    /// Sends one DevTools command and waits for its result, noting the events on the way.
    pub fn call(&mut self, method: &str, params: Value) -> Result<Value> {
        self.next_id += 1;
        let id = self.next_id;
        let message = json!({"id": id, "method": method, "params": params}).to_string();
        self.socket.send(Message::text(message)).map_err(ClientError::Send)?;
        loop {
            let text = match self.socket.read().map_err(ClientError::Receive)? {
                Message::Text(text) => text,
                Message::Close(_) => return Err(ClientError::Closed),
                _ => continue,
            };
            let value: Value = serde_json::from_str(text.as_str())
                .map_err(|error| parse("DevTools sent no JSON", error))?;
            if value["id"] == id {
                if let Some(error) = value.get("error") {
                    return Err(failed(format!("{method}: {error}")));
                }
                return Ok(value["result"].clone());
            }
            self.note_event(&value);
        }
    }

    fn note_event(&mut self, event: &Value) {
        let params = &event["params"];
        match event["method"].as_str() {
            Some("Runtime.consoleAPICalled") => {
                let text: Vec<String> = params["args"]
                    .as_array()
                    .map(|args| {
                        args.iter()
                            .map(|a| {
                                a["value"]
                                    .as_str()
                                    .map(str::to_string)
                                    .unwrap_or_else(|| a["description"].to_string())
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                let line = format!(
                    "console.{}: {}",
                    params["type"].as_str().unwrap_or("?"),
                    text.join(" ")
                );
                if params["type"] == "error" || params["type"] == "assert" {
                    self.errors.push(line.clone());
                }
                self.console.push(line);
            }
            Some("Runtime.exceptionThrown") => {
                let details = &params["exceptionDetails"];
                let description = details["exception"]["description"]
                    .as_str()
                    .or(details["text"].as_str())
                    .unwrap_or("an exception");
                self.errors.push(format!("uncaught: {description}"));
            }
            Some("Log.entryAdded") => {
                let entry = &params["entry"];
                let line = format!(
                    "{}: {} {}",
                    entry["level"].as_str().unwrap_or("?"),
                    entry["text"].as_str().unwrap_or(""),
                    entry["url"].as_str().unwrap_or("")
                );
                if entry["level"] == "error" {
                    self.errors.push(line.clone());
                }
                self.console.push(line);
            }
            _ => {}
        }
    }

    /// Loads `url` and waits for its load event.
    pub fn navigate(&mut self, url: &str) -> Result<()> {
        let result = self.call("Page.navigate", json!({"url": url}))?;
        if let Some(error) = result["errorText"].as_str() {
            return Err(failed(format!("loading {url}: {error}")));
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        while self.evaluate("document.readyState")? != "complete" {
            if Instant::now() > deadline {
                return Err(failed(format!("{url} did not finish loading in 30 s")));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }

    /// The value of a JavaScript expression in the page (promises awaited).
    pub fn evaluate(&mut self, expression: &str) -> Result<Value> {
        let result = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true, "awaitPromise": true}),
        )?;
        if let Some(details) = result.get("exceptionDetails") {
            return Err(failed(format!("evaluating {expression}: {details}")));
        }
        Ok(result["result"]["value"].clone())
    }

    /// Polls `expression` until it is truthy (returns its value) or `timeout` passes.
    pub fn wait_for(&mut self, expression: &str, timeout: Duration) -> Result<Value> {
        let deadline = Instant::now() + timeout;
        loop {
            let value = self.evaluate(expression)?;
            let truthy = !matches!(&value, Value::Null | Value::Bool(false))
                && value != json!(0)
                && value != json!("");
            if truthy {
                return Ok(value);
            }
            if Instant::now() > deadline {
                return Err(failed(format!(
                    "{expression} was not true within {timeout:?}; console: {:?}",
                    self.console
                )));
            }
            std::thread::sleep(Duration::from_millis(25));
        }
    }

    /// A mouse event at page coordinates (`mousePressed`, `mouseMoved`, `mouseReleased`), as a
    /// user's would arrive (pointer events included).
    pub fn mouse(&mut self, kind: &str, x: f64, y: f64) -> Result<()> {
        self.mouse_with(kind, x, y, 0)
    }

    /// As [`Browser::mouse`], with modifier keys held (CDP's bits: 1 Alt, 2 Ctrl, 4 Meta,
    /// 8 Shift).
    pub fn mouse_with(&mut self, kind: &str, x: f64, y: f64, modifiers: u32) -> Result<()> {
        let buttons = if kind == "mouseReleased" { 0 } else { 1 };
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": buttons, "clickCount": 1,
                   "modifiers": modifiers}),
        )
        .map(|_| ())
    }

    /// A key pressed and released (a DOM key name such as `ArrowUp`) on the focused element.
    pub fn key(&mut self, key: &str) -> Result<()> {
        for kind in ["keyDown", "keyUp"] {
            self.call("Input.dispatchKeyEvent", json!({"type": kind, "key": key, "code": key}))?;
        }
        Ok(())
    }

    /// The mouse moved to page coordinates with no button held: a hover.
    pub fn hover(&mut self, x: f64, y: f64) -> Result<()> {
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": "mouseMoved", "x": x, "y": y, "button": "none", "buttons": 0}),
        )
        .map(|_| ())
    }

    /// A touch event (`touchStart`, `touchMove`, `touchEnd`) with these fingers at page
    /// coordinates (none for `touchEnd`).
    pub fn touch(&mut self, kind: &str, fingers: &[(f64, f64)]) -> Result<()> {
        let points: Vec<Value> = fingers
            .iter()
            .enumerate()
            .map(|(id, (x, y))| json!({"x": x, "y": y, "id": id}))
            .collect();
        self.call("Input.dispatchTouchEvent", json!({"type": kind, "touchPoints": points}))
            .map(|_| ())
    }

    /// A PNG of the page as it shows now, written to `path`.
    pub fn screenshot(&mut self, path: &Path) -> Result<Vec<u8>> {
        let result = self.call("Page.captureScreenshot", json!({"format": "png"}))?;
        let data = result["data"].as_str().ok_or_else(|| failed("no screenshot data"))?;
        let png = base64::engine::general_purpose::STANDARD
            .decode(data)
            .map_err(|error| parse("the screenshot is not base64", error))?;
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(io(format!("creating {}", parent.display())))?;
        }
        std::fs::write(path, &png).map_err(io(format!("writing {}", path.display())))?;
        Ok(png)
    }
}

/// Kills a browser that failed half-way through starting.
struct BrowserChild(Option<Child>);

impl Drop for BrowserChild {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            kill_group(child);
        }
    }
}

fn kill_group(child: &mut Child) {
    // SAFETY: a signal to the process group of our own child.
    unsafe { libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL) };
    let _ = child.wait();
}

impl Drop for Browser {
    fn drop(&mut self) {
        kill_group(&mut self.child);
    }
}
