//! CARTA's own binary messages that a plugin-aware client sends beside the plugin's (its ICD:
//! an 8-byte little-endian header {event type, ICD version, request id}, then a protobuf body
//! with carta-protobuf's field numbers): OPEN_FILE and CLOSE_FILE written, OPEN_FILE_ACK read,
//! as a frontend's generated classes would; and a CASA image written from a FITS file with
//! python3-casacore, for the hosts that open images as CARTA does.

use std::path::Path;

use crate::{io, ClientError, Result};

const OPEN_FILE: u16 = 4;
const CLOSE_FILE: u16 = 13;
/// CARTA's OPEN_FILE_ACK event type.
pub const OPEN_FILE_ACK: u16 = 21;
const ICD_VERSION: u16 = 28;

fn frame(event: u16, request_id: u32, body: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(8 + body.len());
    bytes.extend_from_slice(&event.to_le_bytes());
    bytes.extend_from_slice(&ICD_VERSION.to_le_bytes());
    bytes.extend_from_slice(&request_id.to_le_bytes());
    bytes.extend_from_slice(body);
    bytes
}

fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8 & 0x7f) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn put_string(out: &mut Vec<u8>, field: u64, text: &str) {
    put_varint(out, field << 3 | 2);
    put_varint(out, text.len() as u64);
    out.extend_from_slice(text.as_bytes());
}

fn put_sfixed32(out: &mut Vec<u8>, field: u64, value: i32) {
    put_varint(out, field << 3 | 5);
    out.extend_from_slice(&value.to_le_bytes());
}

/// CARTA's OPEN_FILE {directory 1, file 2, hdu 3, file_id 4 (sfixed32), render_mode 5,
/// lel_expr 6}: `file` in `directory` (relative to the host's top-level folder), to be known as
/// `file_id`.
pub fn open_file(request_id: u32, directory: &str, file: &str, file_id: i32) -> Vec<u8> {
    open(request_id, directory, file, "", false, file_id)
}

/// OPEN_FILE of HDU `hdu` of a FITS file (CARTA's strings: "0", "1", …).
pub fn open_hdu(request_id: u32, directory: &str, file: &str, hdu: &str, file_id: i32) -> Vec<u8> {
    open(request_id, directory, file, hdu, false, file_id)
}

/// OPEN_FILE of an image expression (casacore's LEL, `lel_expr` set) over images in
/// `directory`, e.g. `2 * cube.image`.
pub fn open_expression(
    request_id: u32,
    directory: &str,
    expression: &str,
    file_id: i32,
) -> Vec<u8> {
    open(request_id, directory, expression, "", true, file_id)
}

fn open(
    request_id: u32,
    directory: &str,
    file: &str,
    hdu: &str,
    lel_expr: bool,
    file_id: i32,
) -> Vec<u8> {
    let mut body = Vec::new();
    put_string(&mut body, 1, directory);
    put_string(&mut body, 2, file);
    put_string(&mut body, 3, hdu);
    put_sfixed32(&mut body, 4, file_id);
    if lel_expr {
        put_varint(&mut body, 6 << 3);
        put_varint(&mut body, 1);
    }
    frame(OPEN_FILE, request_id, &body)
}

/// CARTA's CLOSE_FILE {file_id 1 (sfixed32)}; -1 closes every image of the session.
pub fn close_file(file_id: i32) -> Vec<u8> {
    let mut body = Vec::new();
    put_sfixed32(&mut body, 1, file_id);
    frame(CLOSE_FILE, 0, &body)
}

/// What an OPEN_FILE_ACK said.
#[derive(Debug)]
pub struct OpenFileAck {
    /// The request id of its header (OPEN_FILE's).
    pub request_id: u32,
    /// Whether the file opened.
    pub success: bool,
    /// The id the client gave.
    pub file_id: i32,
    /// Why not, when it did not.
    pub message: String,
    /// FileInfoExtended's width, height, depth and number of Stokes (field 5), when sent.
    pub shape: Option<[i32; 4]>,
    /// FileInfoExtended's header entries (name, value), as CARTA's frontend reads the WCS.
    pub header: Vec<(String, String)>,
}

/// FileInfoExtended {width 2, height 3, depth 4, stokes 5 (sfixed32), header_entries 7
/// (HeaderEntry {name 1, value 2, …})}: the shape and the header entries.
fn parse_file_info_extended(mut bytes: &[u8], ack: &mut OpenFileAck) -> Result<()> {
    let mut shape = [0i32; 4];
    while !bytes.is_empty() {
        let key = varint(&mut bytes)?;
        let (field, wire) = (key >> 3, key & 7);
        match wire {
            0 => {
                varint(&mut bytes)?;
            }
            1 => {
                take(&mut bytes, 8, "fixed64 field")?;
            }
            5 => {
                let value = take(&mut bytes, 4, "fixed32 field")?;
                if (2..=5).contains(&field) {
                    shape[field as usize - 2] =
                        i32::from_le_bytes([value[0], value[1], value[2], value[3]]);
                }
            }
            2 => {
                let length = varint(&mut bytes)? as usize;
                let mut entry = take(&mut bytes, length, "header entry")?;
                if field == 7 {
                    let (mut name, mut value) = (String::new(), String::new());
                    while !entry.is_empty() {
                        let key = varint(&mut entry)?;
                        match key & 7 {
                            0 => {
                                varint(&mut entry)?;
                            }
                            1 => {
                                take(&mut entry, 8, "numeric value")?;
                            }
                            2 => {
                                let length = varint(&mut entry)? as usize;
                                let text =
                                    String::from_utf8_lossy(take(&mut entry, length, "text")?)
                                        .into_owned();
                                match key >> 3 {
                                    1 => name = text,
                                    2 => value = text,
                                    _ => {}
                                }
                            }
                            wire => {
                                return Err(malformed(format!("header entry wire type {wire}")))
                            }
                        }
                    }
                    ack.header.push((name, value));
                }
            }
            _ => return Err(malformed(format!("file_info_extended wire type {wire}"))),
        }
    }
    ack.shape = Some(shape);
    Ok(())
}

fn malformed(what: impl std::fmt::Display) -> ClientError {
    ClientError::Malformed(format!("OPEN_FILE_ACK: {what}"))
}

fn varint(bytes: &mut &[u8]) -> Result<u64> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let (&byte, rest) = bytes.split_first().ok_or_else(|| malformed("a truncated varint"))?;
        *bytes = rest;
        value |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err(malformed("a varint past 64 bits"))
}

/// Takes `size` bytes off the front of `bytes`.
fn take<'a>(bytes: &mut &'a [u8], size: usize, what: &str) -> Result<&'a [u8]> {
    if bytes.len() < size {
        return Err(malformed(format!("a truncated {what}")));
    }
    let (taken, rest) = bytes.split_at(size);
    *bytes = rest;
    Ok(taken)
}

/// The event type of a frame of CARTA's (its header's first two bytes), if it has a header.
pub fn event_type(frame: &[u8]) -> Option<u16> {
    (frame.len() >= 8 && !frame.starts_with(b"CVOL"))
        .then(|| u16::from_le_bytes([frame[0], frame[1]]))
}

/// The next OPEN_FILE_ACK on `client`'s socket, passing over CARTA's other binary messages
/// (the histogram it sends after each ack that succeeded may still be on its way from the
/// previous open).
pub fn receive_open_file_ack(client: &mut crate::Client) -> Result<OpenFileAck> {
    loop {
        let frame = client.receive_raw_binary()?;
        if event_type(&frame) == Some(OPEN_FILE_ACK) {
            return parse_open_file_ack(&frame);
        }
    }
}

/// Reads an OPEN_FILE_ACK (event 21): success 1, file_id 2 (sfixed32), message 3, the shape and
/// header of file_info_extended 5; the other fields (file info, feature flags, beams) skipped
/// by their wire type.
pub fn parse_open_file_ack(frame: &[u8]) -> Result<OpenFileAck> {
    let mut bytes = frame;
    let header = take(&mut bytes, 8, "header")?;
    let event = u16::from_le_bytes([header[0], header[1]]);
    if event != OPEN_FILE_ACK {
        return Err(malformed(format!("event type {event}, not {OPEN_FILE_ACK}")));
    }
    let request_id = u32::from_le_bytes([header[4], header[5], header[6], header[7]]);
    let mut ack = OpenFileAck {
        request_id,
        success: false,
        file_id: 0,
        message: String::new(),
        shape: None,
        header: Vec::new(),
    };
    while !bytes.is_empty() {
        let key = varint(&mut bytes)?;
        let (field, wire) = (key >> 3, key & 7);
        match wire {
            0 => {
                let value = varint(&mut bytes)?;
                if field == 1 {
                    ack.success = value != 0;
                }
            }
            1 => {
                take(&mut bytes, 8, "fixed64 field")?;
            }
            5 => {
                let value = take(&mut bytes, 4, "fixed32 field")?;
                if field == 2 {
                    ack.file_id = i32::from_le_bytes([value[0], value[1], value[2], value[3]]);
                }
            }
            2 => {
                let length = varint(&mut bytes)? as usize;
                let value = take(&mut bytes, length, "length-delimited field")?;
                if field == 3 {
                    ack.message = String::from_utf8_lossy(value).into_owned();
                } else if field == 5 {
                    parse_file_info_extended(value, &mut ack)?;
                }
            }
            _ => return Err(malformed(format!("wire type {wire}"))),
        }
    }
    Ok(ack)
}

/// Writes `name`, a MIRIAD image of `fits`'s voxels and WCS (a 3-D frequency cube), into
/// `folder` with the MIRIAD I/O library casacore ships (`write_miriad.py`, Debian's
/// python3-casacore and libcasa-mirlib), unless it is there already.
pub fn write_miriad_image(folder: &Path, fits: &str, name: &str) -> Result<()> {
    if folder.join(name).join("image").exists() {
        return Ok(());
    }
    let failed = |why: String| ClientError::Host(format!("writing the MIRIAD image {name}: {why}"));
    let partial = folder.join(format!("{name}.{}.partial", std::process::id()));
    let _ = std::fs::remove_dir_all(&partial);
    let output = std::process::Command::new("/usr/bin/python3")
        .args(["-c", include_str!("write_miriad.py")])
        .arg(folder.join(fits))
        .arg(&partial)
        .output()
        .map_err(io("running /usr/bin/python3 (casacore's mirlib writes the MIRIAD image)"))?;
    if !output.status.success() {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(failed(String::from_utf8_lossy(&output.stderr).trim().to_string()));
    }
    std::fs::rename(&partial, folder.join(name))
        .map_err(io(format!("renaming {}", partial.display())))?;
    Ok(())
}

/// Writes `name`, a CASA image of `fits`'s voxels, into `folder` with python-casacore (Debian's
/// python3-casacore, for /usr/bin/python3), unless it is there already.
pub fn write_casa_image(folder: &Path, fits: &str, name: &str) -> Result<()> {
    let done = |folder: &Path| folder.join(name).join("table.dat").exists();
    if done(folder) {
        return Ok(());
    }
    let failed = |why: String| ClientError::Host(format!("writing the CASA image {name}: {why}"));
    let partial = folder.join(format!("{name}.{}.partial", std::process::id()));
    let script = "import sys\nfrom casacore.images import image\n\
                  image(sys.argv[1]).saveas(sys.argv[2], overwrite=True)\n";
    let status = std::process::Command::new("/usr/bin/python3")
        .args(["-c", script])
        .arg(folder.join(fits))
        .arg(&partial)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .map_err(io("running /usr/bin/python3 (python3-casacore writes the CASA image)"))?;
    if !status.success() {
        return Err(failed(format!("python3-casacore could not convert {fits} ({status})")));
    }
    match std::fs::rename(&partial, folder.join(name)) {
        Ok(()) => Ok(()),
        // Written meanwhile by another process.
        Err(_) if done(folder) => {
            std::fs::remove_dir_all(&partial).ok();
            Ok(())
        }
        Err(error) => Err(failed(format!("renaming {}: {error}", partial.display()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ack_reads_back_its_fields_and_skips_the_others() {
        // success, file_id 5, message, then a fixed32 (feature flags, field 6) and a nested
        // message (file info, field 4) the reader must skip.
        let mut body = vec![0x08, 0x00, 0x15];
        body.extend_from_slice(&5i32.to_le_bytes());
        put_string(&mut body, 3, "x.fits: no such file");
        body.push(6 << 3 | 5);
        body.extend_from_slice(&[1, 2, 3, 4]);
        put_string(&mut body, 4, "nested");
        let ack = parse_open_file_ack(&frame(OPEN_FILE_ACK, 9, &body)).unwrap();
        assert_eq!((ack.request_id, ack.success, ack.file_id), (9, false, 5));
        assert_eq!(ack.message, "x.fits: no such file");
        assert!(parse_open_file_ack(&frame(OPEN_FILE_ACK, 9, &body[..body.len() - 2])).is_err());
        assert!(parse_open_file_ack(&frame(OPEN_FILE, 9, &[])).is_err());
    }
}
