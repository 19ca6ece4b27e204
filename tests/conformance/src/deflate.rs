//! The permessage-deflate check (RFC 7692). tungstenite does not negotiate the extension, so
//! this check speaks the WebSocket framing itself over a plain TCP stream: it offers deflate in
//! the handshake, as a browser does, and checks that the host accepts it, compresses its JSON
//! replies and leaves ZFP bricks and images uncompressed (they do not shrink; CARTA does the
//! same).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::Duration;

use anyhow::{bail, ensure, Context, Result};
use serde_json::{json, Value};

use crate::Target;

/// One reassembled message: whether the host compressed it, its opcode, its (inflated) bytes.
struct Received {
    compressed: bool,
    opcode: u8,
    bytes: Vec<u8>,
}

struct DeflateClient {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    inflater: flate2::Decompress,
}

impl DeflateClient {
    fn connect(host: &Target) -> Result<DeflateClient> {
        let url = host.session_url();
        let rest =
            url.strip_prefix("ws://").with_context(|| format!("{url} is not a ws:// URL"))?;
        let (address, path) = match rest.find('/') {
            Some(slash) => (&rest[..slash], &rest[slash..]),
            None => (rest, "/"),
        };
        let stream = TcpStream::connect(address).with_context(|| format!("connecting to {url}"))?;
        stream.set_read_timeout(Some(Duration::from_secs(60)))?;
        let mut writer = stream.try_clone()?;
        // In one write, as browsers send it: uWebSockets closes a connection whose first
        // segment does not hold the whole request line (`write!` would send "GET " alone).
        let request = format!(
            "GET {path} HTTP/1.1\r\nHost: {address}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Extensions: permessage-deflate; client_max_window_bits\r\n\r\n"
        );
        writer.write_all(request.as_bytes()).context("sending the upgrade request")?;
        let mut reader = BufReader::new(stream);
        let mut status = String::new();
        reader.read_line(&mut status)?;
        ensure!(status.starts_with("HTTP/1.1 101"), "the upgrade was refused: {status:?}");
        let mut extensions = None;
        loop {
            let mut line = String::new();
            reader.read_line(&mut line)?;
            let line = line.trim_end();
            if line.is_empty() {
                break;
            }
            if let Some((name, value)) = line.split_once(':') {
                if name.eq_ignore_ascii_case("sec-websocket-extensions") {
                    extensions = Some(value.trim().to_string());
                }
            }
        }
        let extensions = extensions.context("the host did not answer the deflate offer")?;
        ensure!(
            extensions.contains("permessage-deflate"),
            "the host answered with extensions {extensions:?}, not permessage-deflate"
        );
        // Raw deflate, one inflater for the connection: with context takeover the host's
        // messages refer back to earlier ones.
        Ok(DeflateClient { reader, writer, inflater: flate2::Decompress::new(false) })
    }

    /// Sends a masked text frame, uncompressed (the extension lets each message choose).
    fn send_text(&mut self, text: &str) -> Result<()> {
        self.send_frame(text.as_bytes(), false)
    }

    /// Sends a masked text frame compressed, as browsers send theirs once deflate is agreed.
    fn send_compressed(&mut self, request: &Value) -> Result<()> {
        let mut deflater = flate2::Compress::new(flate2::Compression::default(), false);
        let input = request.to_string().into_bytes();
        let mut output = Vec::with_capacity(input.len() + 64);
        deflater.compress_vec(&input, &mut output, flate2::FlushCompress::Sync)?;
        ensure!(output.ends_with(&[0x00, 0x00, 0xff, 0xff]), "no sync-flush tail");
        output.truncate(output.len() - 4);
        self.send_frame(&output, true)
    }

    fn send_frame(&mut self, payload: &[u8], compressed: bool) -> Result<()> {
        let mut frame = vec![if compressed { 0xC1 } else { 0x81 }];
        match payload.len() {
            length @ 0..=125 => frame.push(0x80 | length as u8),
            length @ 126..=65535 => {
                frame.push(0x80 | 126);
                frame.extend_from_slice(&(length as u16).to_be_bytes());
            }
            length => {
                frame.push(0x80 | 127);
                frame.extend_from_slice(&(length as u64).to_be_bytes());
            }
        }
        let mask = [0x37, 0xfa, 0x21, 0x3d];
        frame.extend_from_slice(&mask);
        frame.extend(payload.iter().enumerate().map(|(i, byte)| byte ^ mask[i % 4]));
        self.writer.write_all(&frame).context("sending")
    }

    fn send(&mut self, request: &Value) -> Result<()> {
        self.send_text(&request.to_string())
    }

    /// The next data message, reassembled from its frames and inflated when compressed.
    fn receive(&mut self) -> Result<Received> {
        let mut message: Option<Received> = None;
        loop {
            let mut head = [0u8; 2];
            self.reader.read_exact(&mut head).context("receiving")?;
            let (fin, rsv1, opcode) = (head[0] & 0x80 != 0, head[0] & 0x40 != 0, head[0] & 0x0f);
            ensure!(head[1] & 0x80 == 0, "the host masked a frame");
            let length = match head[1] & 0x7f {
                126 => {
                    let mut bytes = [0u8; 2];
                    self.reader.read_exact(&mut bytes)?;
                    u16::from_be_bytes(bytes) as usize
                }
                127 => {
                    let mut bytes = [0u8; 8];
                    self.reader.read_exact(&mut bytes)?;
                    u64::from_be_bytes(bytes) as usize
                }
                length => length as usize,
            };
            let mut payload = vec![0u8; length];
            self.reader.read_exact(&mut payload)?;
            match opcode {
                0x8 => bail!("the host closed the connection"),
                0x9 | 0xA => continue,
                0x0 => {
                    let partial = message.as_mut().context("a continuation frame with no start")?;
                    ensure!(!rsv1, "RSV1 set on a continuation frame");
                    partial.bytes.extend_from_slice(&payload);
                }
                0x1 | 0x2 => {
                    ensure!(message.is_none(), "a new message inside a fragmented one");
                    message = Some(Received { compressed: rsv1, opcode, bytes: payload });
                }
                other => bail!("unknown opcode {other:#x}"),
            }
            if fin {
                let mut message = message.take().expect("a message was started");
                if message.compressed {
                    message.bytes = self.inflate(&message.bytes)?;
                }
                return Ok(message);
            }
        }
    }

    fn inflate(&mut self, compressed: &[u8]) -> Result<Vec<u8>> {
        // RFC 7692 §7.2.2: the sender removed the empty stored block's tail; put it back.
        let mut input = compressed.to_vec();
        input.extend_from_slice(&[0x00, 0x00, 0xff, 0xff]);
        let mut output = Vec::with_capacity(input.len() * 4 + 1024);
        let mut consumed = 0;
        while consumed < input.len() {
            if output.len() == output.capacity() {
                output.reserve(output.capacity());
            }
            let before = self.inflater.total_in();
            self.inflater
                .decompress_vec(&input[consumed..], &mut output, flate2::FlushDecompress::Sync)
                .context("inflating a compressed message")?;
            let used = (self.inflater.total_in() - before) as usize;
            consumed += used;
            ensure!(used > 0 || output.len() == output.capacity(), "the inflater stalled");
        }
        Ok(output)
    }

    fn receive_json(&mut self) -> Result<(Received, Value)> {
        let message = self.receive()?;
        ensure!(message.opcode == 0x1, "expected a text frame, got opcode {}", message.opcode);
        let json = serde_json::from_slice(&message.bytes)
            .context("a text message that does not inflate to JSON")?;
        Ok((message, json))
    }
}

/// Deflate is negotiated; JSON replies arrive compressed and inflate to the right message;
/// brick and image frames arrive uncompressed.
pub fn check(host: &Target, _data: &Path) -> Result<()> {
    let mut client = DeflateClient::connect(host)?;
    if host.traits.silent_on_connect {
        client.send(&json!({"type": "FileList"}))?;
    }
    let (message, list) = client.receive_json()?;
    ensure!(list["type"] == "FileList", "the first message is {list:.200}");
    ensure!(message.compressed, "the FileList (JSON) arrived uncompressed");
    client.send(&json!({"type": "FileSelect", "file": crate::SMALL, "request_id": 2}))?;
    let (message, description) = client.receive_json()?;
    ensure!(description["type"] == "BigFileDimensions", "{description:.200}");
    ensure!(message.compressed, "BigFileDimensions arrived uncompressed");
    client.send(&json!({"type": "Volume", "request_id": 3, "level": description["coarsest"], "binary": true}))?;
    let mut bricks = 0;
    loop {
        let message = client.receive()?;
        if message.opcode == 0x2 {
            ensure!(!message.compressed, "a ZFP brick frame was compressed");
            let (header, _) = protocol::split_binary_frame(&message.bytes)?;
            ensure!(header["type"] == "Volume", "{header:.200}");
            bricks += 1;
            continue;
        }
        let json: Value = serde_json::from_slice(&message.bytes)?;
        ensure!(json["type"] == "VolumeDone", "unexpected {json:.200}");
        ensure!(message.compressed, "VolumeDone (JSON) arrived uncompressed");
        ensure!(json["bricks"] == bricks, "VolumeDone says {}, {bricks} arrived", json["bricks"]);
        break;
    }
    let mut image = crate::image_request(64, 48, "jpeg", 4);
    image["binary"] = json!(true);
    client.send(&image)?;
    let message = client.receive()?;
    ensure!(message.opcode == 0x2 && !message.compressed, "the JPEG frame was compressed");
    let (header, jpeg) = protocol::split_binary_frame(&message.bytes)?;
    ensure!(header["type"] == "Image" && jpeg.starts_with(&[0xFF, 0xD8]), "{header:.200}");
    // A compressed request is understood, and a second JSON reply inflates with the context
    // the first ones left.
    client.send_compressed(&json!({"type": "FileList", "request_id": 5}))?;
    let (message, again) = client.receive_json()?;
    ensure!(again["type"] == "FileList" && again["request_id"] == 5, "{again:.200}");
    ensure!(message.compressed, "the second FileList arrived uncompressed");
    Ok(())
}
