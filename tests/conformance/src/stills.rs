//! Frames never wait behind frames: a small still in one session while another session's large
//! one is being drawn, a large frame stopped by its session's next request or by its close, and
//! the per-frame cost budget. Timings here are bounds with a wide margin (a few times a frame's
//! own time), not measurements; `cvol-bench serve` measures.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{ensure, Context, Result};
use serde_json::{json, Value};

use crate::{image_request, Target, RADIO};

/// A frame of the radio cube that takes seconds on a CPU: 2048² at a fine step, within the
/// default budget (7.5·10⁹ samples against 2·10¹⁰).
fn large(id: u64) -> Value {
    let mut request = image_request(2048, 2048, "jpeg", id);
    request["step"] = json!(0.1);
    request
}

fn small(id: u64) -> Value {
    image_request(128, 96, "jpeg", id)
}

/// A session with the radio cube selected.
fn session(host: &Target) -> Result<crate::Client> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(RADIO)?;
    Ok(client)
}

/// How long one small frame takes on an idle host (the best of three, after a warm-up).
fn small_alone(client: &mut crate::Client) -> Result<Duration> {
    let mut best = Duration::MAX;
    for id in 1..=4 {
        let started = Instant::now();
        client.send(&small(id))?;
        ensure!(client.expect("Image")?.json["request_id"] == id, "reply to another request");
        if id > 1 {
            best = best.min(started.elapsed());
        }
    }
    Ok(best)
}

/// While session A's large frame is drawn, session B's small one takes a few times its own
/// time; then A's next request stops A's large frame, whose reply never comes, and A's new
/// frame arrives within its own time and 100 ms (plus this machine's margin).
pub(crate) fn check_fair_and_cancelled(host: &Target) -> Result<()> {
    let mut a = session(host)?;
    let mut b = session(host)?;
    let alone = small_alone(&mut b)?;
    a.send(&large(100))?;
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    b.send(&small(200))?;
    let reply = b.expect("Image")?;
    let beside = started.elapsed();
    ensure!(reply.json["request_id"] == 200, "B got {}", reply.json);
    let bound = alone * 4 + Duration::from_millis(400);
    ensure!(
        beside <= bound,
        "B's small frame took {beside:?} beside A's large one (alone {alone:?}, bound {bound:?})"
    );
    let started = Instant::now();
    a.send(&small(101))?;
    let reply = a.expect("Image")?;
    let replaced = started.elapsed();
    ensure!(
        reply.json["request_id"] == 101,
        "A's first reply is {} (the large frame was sent, or not stopped)",
        reply.json["request_id"]
    );
    let bound = alone * 2 + Duration::from_millis(100) + Duration::from_millis(400);
    ensure!(
        replaced <= bound,
        "A's next frame took {replaced:?} (alone {alone:?}, bound {bound:?})"
    );
    // Nothing of the large frame follows.
    a.send(&json!({"type": "FileList", "request_id": 102}))?;
    let next = a.receive()?.json;
    ensure!(next["type"] == "FileList", "a stale frame arrived: {next:.200}");
    a.close();
    b.close();
    Ok(())
}

/// A session that closes while its large frame is drawn stops it: another session's small frame
/// then takes about its own time.
pub(crate) fn check_closed_session_stops(host: &Target) -> Result<()> {
    let mut b = session(host)?;
    let alone = small_alone(&mut b)?;
    let mut a = session(host)?;
    a.send(&large(300))?;
    std::thread::sleep(Duration::from_millis(300));
    a.close();
    // The host sees the close within a moment; after that no tile of A's frame is drawn.
    std::thread::sleep(Duration::from_millis(200));
    let mut worst = Duration::ZERO;
    for id in 400..403 {
        let started = Instant::now();
        b.send(&small(id))?;
        ensure!(b.expect("Image")?.json["request_id"] == id, "reply to another request");
        worst = worst.max(started.elapsed());
    }
    let bound = alone * 2 + Duration::from_millis(300);
    ensure!(worst <= bound, "after A closed, B's frames took up to {worst:?} (alone {alone:?})");
    b.close();
    Ok(())
}

/// A frame estimated past the budget is refused with `limit_exceeded` naming it; the session
/// goes on.
pub(crate) fn check_cost_budget(host: &Target) -> Result<()> {
    let mut client = session(host)?;
    let mut request = image_request(4096, 4096, "jpeg", 500);
    request["step"] = json!(0.01);
    client.send(&request)?;
    let error = client.expect_error("limit_exceeded")?;
    let message = error["message"].as_str().context("message")?;
    ensure!(
        error["request_id"] == 500 && message.contains("max_frame_samples"),
        "the refusal does not name the budget: {error}"
    );
    client.send(&small(501))?;
    ensure!(client.expect("Image")?.json["request_id"] == 501, "no frame after the refusal");
    client.close();
    Ok(())
}

/// A progressive request gets a preview of a quarter of its pixels, then the frame asked for,
/// both with its id: the frame is the one a plain request gets (as the renderer crate draws
/// it), and on the CPU ray caster the preview is exactly its pixels of even column and row (the
/// frame's own rays, which it does not trace twice). A newer request after the preview replaces
/// the final frame, which never comes.
pub(crate) fn check_progressive(host: &Target, data: &Path) -> Result<()> {
    let mut client = session(host)?;
    let cube = cube::Cube::open(data.join(RADIO))?;
    let mut request = image_request(321, 241, "png", 600);
    request["progressive"] = json!(true);
    client.send(&request)?;
    let preview = client.expect("Image")?.json;
    ensure!(
        preview["request_id"] == 600 && preview["stage"] == "preview",
        "the first reply is not the preview: {preview:.300}"
    );
    ensure!(preview["width"] == 161 && preview["height"] == 121, "preview size: {preview:.300}");
    let full = client.expect("Image")?.json;
    ensure!(
        full["request_id"] == 600 && full["stage"] == "final" && full["width"] == 321,
        "the second reply is not the final frame: {full:.300}"
    );
    let decoded = |reply: &Value| -> Result<render::Frame> {
        use base64::Engine;
        let text = reply["data"].as_str().context("data")?;
        Ok(render::encode::decode(&base64::engine::general_purpose::STANDARD.decode(text)?)?)
    };
    let (preview, full) = (decoded(&preview)?, decoded(&full)?);
    request.as_object_mut().context("request")?.remove("progressive");
    let plain = crate::local_render(&cube, &request)?;
    let psnr = render::psnr(&full, &plain);
    ensure!(psnr >= 60.0, "the final frame against a plain one: {psnr:.1} dB");
    let renderer = render::Renderer::shared(render::RendererChoice::Auto, 1 << 30)?;
    if !renderer.is_gpu() {
        ensure!(
            preview == render::even_pixels(&full),
            "the preview is not the final frame's pixels of even column and row"
        );
    }
    // A plain request has no stage.
    client.send(&small(601))?;
    let plain = client.expect("Image")?.json;
    ensure!(plain.get("stage").is_none(), "a stage on a plain request: {plain:.300}");
    // The user moves on after the preview of a slow frame.
    let mut slow = large(602);
    slow["progressive"] = json!(true);
    client.send(&slow)?;
    let preview = client.expect("Image")?.json;
    ensure!(preview["stage"] == "preview" && preview["request_id"] == 602, "{preview:.300}");
    client.send(&small(603))?;
    let next = client.expect("Image")?.json;
    ensure!(
        next["request_id"] == 603,
        "after the preview, the superseded final frame arrived: {next:.300}"
    );
    client.send(&json!({"type": "FileList", "request_id": 604}))?;
    let after = client.receive()?.json;
    ensure!(after["type"] == "FileList", "a stale frame arrived: {after:.200}");
    client.close();
    Ok(())
}
