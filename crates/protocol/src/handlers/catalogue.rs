//! The Catalogue handler: a source list of the served root (`catalogue.rs` reads it) placed in
//! the cube through its WCS (wcslib, `Cube::world_to_voxels`): the position columns found by
//! name, the spectral coordinate converted to the cube's spectral axis (frequency, radio or
//! optical velocity, wavelength) with the rest frequency, every row placed or rejected with its
//! line and the reason.

use cube::Cube;

use crate::catalogue::{self, Table};
use crate::error::{ErrorCode, ProtocolError, Result};
use crate::messages::{self, CatalogueColumn, CatalogueRejection, CatalogueSource};
use crate::service::Service;

/// The largest catalogue file read.
const MAX_CATALOGUE_BYTES: u64 = 16 << 20;
const C: f64 = 299_792_458.0;

const LONGITUDE: &[&str] = &["ra", "ra_deg", "raj2000", "ra_j2000", "alpha"];
const LATITUDE: &[&str] = &["dec", "dec_deg", "dej2000", "decj2000", "dec_j2000", "delta"];
const GALACTIC_LONGITUDE: &[&str] = &["glon", "l", "gal_lon"];
const GALACTIC_LATITUDE: &[&str] = &["glat", "b", "gal_lat"];
const FREQUENCY: &[&str] = &["freq", "frequency", "nu"];
const RADIO: &[&str] = &["v_rad", "vrad", "velocity_radio"];
const OPTICAL: &[&str] = &["v_opt", "vopt", "velocity_optical", "cz"];
/// A column naming each row's celestial frame (most catalogues have none: their positions are
/// then taken in the cube's own frame).
const FRAME: &[&str] = &["frame", "radesys", "coosys", "system"];

/// Whether a row's stated `frame` can be placed in a cube whose celestial axes are galactic
/// (`galactic`) or equatorial: positions are not converted between frames (ICRS and FK5 J2000
/// differ by tens of milliarcseconds, far below a cube's voxel, and are taken alike).
fn frame_fits(frame: &str, galactic: bool) -> std::result::Result<(), String> {
    match (frame.trim().to_lowercase().as_str(), galactic) {
        ("icrs" | "fk5" | "j2000" | "equatorial", false) | ("galactic" | "gal", true) => Ok(()),
        ("icrs" | "fk5" | "j2000" | "equatorial", true) => Err(format!(
            "frame {frame:?}: an equatorial position in a galactic cube (not converted)"
        )),
        ("galactic" | "gal", false) => Err(format!(
            "frame {frame:?}: a galactic position in an equatorial cube (not converted)"
        )),
        ("fk4" | "b1950", _) => {
            Err(format!("frame {frame:?}: B1950 positions are not precessed; give J2000 or ICRS"))
        }
        _ => Err(format!("unknown frame {frame:?} (icrs, fk5, galactic)")),
    }
}

/// A catalogue's spectral coordinate, in SI.
#[derive(Clone, Copy, Debug)]
enum Spectral {
    Frequency(f64),
    Radio(f64),
    Optical(f64),
}

/// `value` as the cube's spectral axis of `kind` (CTYPE's first four letters) has it, in SI.
fn on_axis(kind: &str, value: Spectral, rest: Option<f64>) -> std::result::Result<f64, String> {
    let rest = || {
        rest.filter(|r| r.is_finite() && *r > 0.0)
            .ok_or("no rest frequency to convert with (the header has none; give rest_frequency)")
    };
    let frequency = || -> std::result::Result<f64, String> {
        Ok(match value {
            Spectral::Frequency(f) => f,
            Spectral::Radio(v) => rest()? * (1.0 - v / C),
            Spectral::Optical(v) => rest()? / (1.0 + v / C),
        })
    };
    match (kind, value) {
        ("FREQ", _) => frequency(),
        ("VRAD", Spectral::Radio(v)) => Ok(v),
        ("VRAD", _) => Ok(C * (1.0 - frequency()? / rest()?)),
        ("VOPT" | "VELO" | "FELO", Spectral::Optical(v)) => Ok(v),
        ("VOPT" | "VELO" | "FELO", _) => Ok(C * (rest()? / frequency()? - 1.0)),
        ("WAVE", _) => Ok(C / frequency()?),
        (other, _) => {
            Err(format!("the cube's spectral axis ({other}) is not one a catalogue is placed on"))
        }
    }
}

fn find(table: &Table, names: &[&str]) -> Option<usize> {
    table.columns.iter().position(|c| names.contains(&c.name.as_str()))
}

pub(crate) fn catalogue(
    service: &Service,
    name: String,
    cube: &Cube,
    request: &messages::CatalogueRequest,
) -> Result<messages::CatalogueReply> {
    let file = &request.catalogue;
    if let Some(rest) = request.rest_frequency.filter(|r| !(r.is_finite() && *r > 0.0)) {
        return Err(ProtocolError::new(
            ErrorCode::BadField,
            format!("rest_frequency {rest} is not a positive frequency in Hz"),
        ));
    }
    let bad = |why: String| ProtocolError::new(ErrorCode::BadFile, format!("{file}: {why}"));
    let path = service.root.resolve(file)?;
    let size = match std::fs::metadata(&path) {
        Ok(metadata) if metadata.is_file() => metadata.len(),
        _ => {
            return Err(ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("{file:?} is not a file"),
            ))
        }
    };
    // A huge file is read up to the bound, to its last whole line: the first rows are placed
    // and the reply says the rest were not read.
    let mut bytes = Vec::new();
    std::fs::File::open(&path)
        .and_then(|f| {
            std::io::Read::read_to_end(&mut std::io::Read::take(f, MAX_CATALOGUE_BYTES), &mut bytes)
        })
        .map_err(|e| bad(e.to_string()))?;
    let cut_bytes = size > MAX_CATALOGUE_BYTES;
    if cut_bytes {
        bytes.truncate(bytes.iter().rposition(|&b| b == b'\n').map_or(0, |n| n + 1));
    }
    let text = String::from_utf8(bytes).map_err(|_| bad("not UTF-8 text".into()))?;
    let table = catalogue::parse(&text).map_err(bad)?;
    let truncated = if table.more_rows {
        Some(format!("only the first {} rows are read (the file has more)", catalogue::MAX_ROWS))
    } else if cut_bytes {
        Some(format!(
            "only the first {} MiB ({} rows) of {size} bytes are read",
            MAX_CATALOGUE_BYTES >> 20,
            table.rows.len()
        ))
    } else {
        None
    };

    let axes = cube.axes();
    let celestial =
        axes.celestial.as_ref().ok_or_else(|| bad(format!("{name} has no celestial axes")))?;
    let [lng, lat] = celestial.axes;
    let galactic = axes.axes[lng].ctype.starts_with("GLON");
    let (lng_names, lat_names) =
        if galactic { (GALACTIC_LONGITUDE, GALACTIC_LATITUDE) } else { (LONGITUDE, LATITUDE) };
    let lng_column = find(&table, lng_names);
    let lat_column = find(&table, lat_names);
    let (Some(lng_column), Some(lat_column)) = (lng_column, lat_column) else {
        return Err(bad(format!(
            "no {} columns (one of {lng_names:?} and one of {lat_names:?})",
            if galactic { "galactic longitude and latitude" } else { "RA and Dec" }
        )));
    };
    let z_axis = cube.z_axis();
    let spectral_axis = axes.spectral.as_ref().filter(|s| Some(s.axis) == z_axis);
    let spectral_column = [(FREQUENCY, 0), (RADIO, 1), (OPTICAL, 2)]
        .iter()
        .find_map(|(names, kind)| find(&table, names).map(|column| (column, *kind)));
    if z_axis.is_some() && cube.shape().z > 1 && spectral_column.is_none() {
        return Err(bad(format!(
            "no spectral column for {name}'s spectral axis (one of {FREQUENCY:?}, {RADIO:?}, {OPTICAL:?})"
        )));
    }
    let rest = request.rest_frequency.or_else(|| {
        let spectral = axes.spectral.as_ref()?;
        spectral.rest_frequency_hz.or(spectral.rest_wavelength_m.map(|l| C / l))
    });
    let served: Vec<usize> = [Some(0), Some(1), z_axis].into_iter().flatten().collect();
    if served.iter().take(2).any(|&a| a != lng && a != lat) {
        return Err(bad(format!("{name}'s x and y are not its celestial axes")));
    }

    let frame_column = find(&table, FRAME);
    let mut rejected = Vec::new();
    let mut placed_rows = Vec::new();
    let mut world = Vec::new();
    for (line, fields) in &table.rows {
        let field = |column: usize| {
            fields
                .get(column)
                .filter(|f| !f.is_empty())
                .ok_or_else(|| format!("no {} field", table.columns[column].name))
        };
        let point = (|| -> std::result::Result<Vec<f64>, String> {
            if let Some(column) = frame_column {
                frame_fits(field(column)?, galactic)?;
            }
            let sexagesimal_hours = !galactic;
            let longitude = catalogue::angle(
                field(lng_column)?,
                &table.columns[lng_column].unit,
                sexagesimal_hours,
            )
            .map_err(|why| format!("{}: {why}", table.columns[lng_column].name))?;
            let latitude =
                catalogue::angle(field(lat_column)?, &table.columns[lat_column].unit, false)
                    .map_err(|why| format!("{}: {why}", table.columns[lat_column].name))?;
            let mut point = Vec::with_capacity(served.len());
            for &axis in &served {
                if axis == lng {
                    point.push(longitude);
                } else if axis == lat {
                    point.push(latitude);
                } else {
                    let Some((column, kind)) = spectral_column else {
                        return Err("no spectral column".into());
                    };
                    let Some(spectral_axis) = spectral_axis else {
                        return Err(format!("{name}'s z axis is not spectral"));
                    };
                    let unit = &table.columns[column].unit;
                    let value = catalogue::spectral(field(column)?, unit, kind > 0)
                        .map_err(|why| format!("{}: {why}", table.columns[column].name))?;
                    let value = match kind {
                        0 => Spectral::Frequency(value),
                        1 => Spectral::Radio(value),
                        _ => Spectral::Optical(value),
                    };
                    point.push(on_axis(&spectral_axis.kind, value, rest)?);
                }
            }
            Ok(point)
        })();
        match point {
            Ok(point) => {
                world.push(point);
                placed_rows.push((*line, fields));
            }
            Err(reason) => rejected.push(CatalogueRejection { line: *line, reason }),
        }
    }
    let (_, voxels) = cube
        .world_to_voxels(&world)
        .map_err(|e| bad(e.to_string()))?
        .ok_or_else(|| bad(format!("{name} has no world coordinates")))?;
    let shape = cube.shape().to_array();
    let mut sources = Vec::new();
    for ((line, fields), voxel) in placed_rows.into_iter().zip(voxels) {
        match voxel {
            Ok(voxel) if (0..3).all(|k| voxel[k] >= -0.5 && voxel[k] <= shape[k] as f64 - 0.5) => {
                sources.push(CatalogueSource { line, voxel, fields: fields.clone() });
            }
            Ok(voxel) => rejected.push(CatalogueRejection {
                line,
                reason: format!(
                    "outside the cube: voxel [{:.1}, {:.1}, {:.1}] of {shape:?}",
                    voxel[0], voxel[1], voxel[2]
                ),
            }),
            Err(reason) => rejected.push(CatalogueRejection { line, reason }),
        }
    }
    rejected.sort_by_key(|r| r.line);
    let column_name = |column: Option<usize>| column.map(|c| table.columns[c].name.clone());
    Ok(messages::CatalogueReply {
        message_type: "Catalogue",
        request_id: request.request_id,
        catalogue: service.root.relative_name(&path),
        format: table.format,
        file: name,
        file_id: request.file_id,
        columns: table
            .columns
            .iter()
            .map(|c| CatalogueColumn { name: c.name.clone(), unit: c.unit.clone() })
            .collect(),
        position_columns: [
            column_name(Some(lng_column)),
            column_name(Some(lat_column)),
            column_name(spectral_column.map(|(c, _)| c)),
        ],
        sources,
        rejected,
        truncated,
    })
}
