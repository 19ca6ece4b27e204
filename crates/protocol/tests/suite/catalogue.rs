//! Catalogues placed in the cube, against astropy: rows written from astropy's world coordinates
//! of known voxels (RA/Dec in degrees and sexagesimal; frequency in GHz, radio velocity in km/s
//! and optical velocity in m/s from astropy's Doppler equivalencies) come back at those voxels,
//! in CSV and SoFiA-2's text format; bad rows are reported with their line numbers.

use crate::common;

use std::process::Command;

use common::Harness;
use serde_json::{json, Value};

const ASTROPY: &str = r#"
import json, sys, warnings
import numpy as np
import astropy.units as u
from astropy.io import fits
from astropy.wcs import WCS, FITSFixedWarning
warnings.simplefilter("ignore", FITSFixedWarning)
header = fits.getheader(sys.argv[1])
w = WCS(header)
voxels = np.array(json.loads(sys.argv[2]), dtype=np.float64)
world = w.all_pix2world(voxels, 0)
rest = header["RESTFRQ"] * u.Hz
f = world[:, 2] * u.Hz
print(json.dumps({
    "ra": world[:, 0].tolist(), "dec": world[:, 1].tolist(), "freq_ghz": (f.to(u.GHz)).value.tolist(),
    "vrad_kms": f.to(u.km / u.s, equivalencies=u.doppler_radio(rest)).value.tolist(),
    "vopt_ms": f.to(u.m / u.s, equivalencies=u.doppler_optical(rest)).value.tolist(),
    "back": w.all_world2pix(world, 0).tolist(),
}))
"#;

fn sexagesimal(value: f64, hours: bool) -> String {
    let sign = if value < 0.0 { "-" } else { "" };
    let v = value.abs() / if hours { 15.0 } else { 1.0 };
    let (whole, minutes) = (v.trunc(), (v.fract() * 60.0).trunc());
    let seconds = (v * 3600.0) - whole * 3600.0 - minutes * 60.0;
    format!("{sign}{whole:02}:{minutes:02}:{seconds:012.9}")
}

fn placed(reply: &Value, line: u64) -> [f64; 3] {
    let source = reply["sources"].as_array().unwrap().iter().find(|s| s["line"] == line);
    let source = source.unwrap_or_else(|| panic!("line {line} not placed: {reply}"));
    [0, 1, 2].map(|k| source["voxel"][k].as_f64().unwrap())
}

#[test]
fn catalogue_rows_land_where_astropy_puts_them_and_bad_rows_are_reported() {
    let mut harness = Harness::new(cube::Shape3::new(40, 30, 20));
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let voxels = [[5.25, 7.75, 3.0], [20.0, 15.0, 10.0], [38.6, 1.2, 18.7], [0.0, 29.0, 0.0]];
    let output = Command::new("python3")
        .arg("-c")
        .arg(ASTROPY)
        .arg(&harness.path)
        .arg(json!(voxels).to_string())
        .output()
        .expect("python3");
    assert!(output.status.success(), "astropy: {}", String::from_utf8_lossy(&output.stderr));
    let astropy: Value = serde_json::from_slice(&output.stdout).unwrap();
    let column = |name: &str| -> Vec<f64> {
        astropy[name].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    };
    let (ra, dec) = (column("ra"), column("dec"));

    // CSV: degrees and frequency in GHz; a sexagesimal row; then the rows that cannot be placed.
    let mut csv = String::from("# sources, generated\nname,RA [deg],Dec,freq [GHz]\n");
    for (i, f) in column("freq_ghz").iter().enumerate() {
        csv += &format!("\"src {i}\",{:.12},{:.12},{f:.15}\n", ra[i], dec[i]);
    }
    let freq = column("freq_ghz");
    csv += &format!(
        "sexagesimal,{},{},{:.15}\n",
        sexagesimal(ra[1], true),
        sexagesimal(dec[1], false),
        freq[1]
    );
    csv += &format!("no dec,{:.9},,{:.12}\n", ra[1], freq[1]); // line 8
    csv += &format!("nan,nan,{:.9},{:.12}\n", dec[1], freq[1]); // line 9
    csv += &format!("far,{:.9},{:.9},{:.12}\n", ra[1] + 1.0, dec[1], freq[1]); // line 10
    csv += &format!("off band,{:.9},{:.9},1.3\n", ra[1], dec[1]); // line 11
    csv += "short,180.0\n"; // line 12
    std::fs::write(harness.dir.path().join("sources.csv"), csv).unwrap();
    let frames =
        harness.reply(json!({"type": "Catalogue", "request_id": 3, "catalogue": "sources.csv"}));
    let reply = &frames[0].0;
    assert_eq!(reply["type"], "Catalogue", "{reply}");
    assert_eq!(reply["format"], "csv");
    assert_eq!(reply["position_columns"], json!(["ra", "dec", "freq"]));
    for (i, voxel) in voxels.iter().enumerate() {
        let ours = placed(reply, 3 + i as u64);
        for k in 0..3 {
            let theirs = astropy["back"][i][k].as_f64().unwrap();
            assert!(
                (ours[k] - theirs).abs() < 1e-6 && (ours[k] - voxel[k]).abs() < 1e-6,
                "row {i}: {ours:?} vs astropy {theirs} / {voxel:?}"
            );
        }
    }
    let sexagesimal_row = placed(reply, 7);
    assert!(
        (0..3).all(|k| (sexagesimal_row[k] - voxels[1][k]).abs() < 1e-4),
        "{sexagesimal_row:?}"
    );
    let rejected: Vec<(u64, String)> = reply["rejected"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["line"].as_u64().unwrap(), r["reason"].as_str().unwrap().to_string()))
        .collect();
    let reason = |line: u64| {
        rejected
            .iter()
            .find(|(l, _)| *l == line)
            .map(|(_, r)| r.clone())
            .unwrap_or_else(|| panic!("line {line}: {rejected:?}"))
    };
    assert!(reason(8).contains("no dec field"), "{}", reason(8));
    assert!(reason(9).contains("ra") && reason(9).contains("finite"), "{}", reason(9));
    assert!(reason(10).contains("outside the cube"), "{}", reason(10));
    assert!(reason(11).contains("outside the cube"), "{}", reason(11));
    assert!(reason(12).contains("no dec field"), "{}", reason(12));
    assert_eq!(rejected.len(), 5, "{rejected:?}");
    assert_eq!(reply["sources"].as_array().unwrap().len(), 5);

    // Radio velocity in km/s (CSV), optical in m/s (SoFiA-2's text catalogue): the same voxels.
    let mut radio = String::from("ra,dec,v_rad (km/s)\n");
    for (i, v) in column("vrad_kms").iter().enumerate() {
        radio += &format!("{:.12},{:.12},{v:.12}\n", ra[i], dec[i]);
    }
    std::fs::write(harness.dir.path().join("radio.csv"), radio).unwrap();
    let mut sofia = String::from("# SoFiA source catalogue\n# Creator: SoFiA 2.5.1\n#\n#        1     2        3         4          5\n#     name    id       ra       dec      v_opt\n#        -     -      deg       deg        m/s\n#\n");
    for (i, v) in column("vopt_ms").iter().enumerate() {
        sofia += &format!("  \"SoFiA J{i} +1\" {i} {:.12} {:.12} {v:.9}\n", ra[i], dec[i]);
    }
    std::fs::write(harness.dir.path().join("sofia_cat.txt"), sofia).unwrap();
    for (file, format, spectral, first_line) in
        [("radio.csv", "csv", "v_rad", 2), ("sofia_cat.txt", "sofia", "v_opt", 8)]
    {
        let frames = harness.reply(json!({"type": "Catalogue", "catalogue": file}));
        let reply = &frames[0].0;
        assert_eq!(reply["format"], format, "{reply}");
        assert_eq!(reply["position_columns"][2], spectral);
        assert!(reply["rejected"].as_array().unwrap().is_empty(), "{reply}");
        for (i, voxel) in voxels.iter().enumerate() {
            let ours = placed(reply, first_line + i as u64);
            assert!(
                (0..3).all(|k| (ours[k] - voxel[k]).abs() < 1e-6),
                "{file} row {i}: {ours:?} vs {voxel:?}"
            );
        }
    }

    // Refused whole, each an Error naming the file, the session going on.
    std::fs::write(harness.dir.path().join("units.csv"), "ra,dec,freq [furlong]\n180,-30,1\n")
        .unwrap();
    std::fs::write(harness.dir.path().join("nopos.csv"), "name,flux\na,1\n").unwrap();
    std::fs::write(harness.dir.path().join("binary.csv"), [0xff, 0xfe, 0x00, 0x41]).unwrap();
    for (request, code, says) in [
        (
            json!({"type": "Catalogue", "catalogue": "nopos.csv"}),
            "bad_file",
            "no RA and Dec columns",
        ),
        (json!({"type": "Catalogue", "catalogue": "binary.csv"}), "bad_file", "UTF-8"),
        (json!({"type": "Catalogue", "catalogue": "../x.csv"}), "unknown_file", "x.csv"),
        (json!({"type": "Catalogue", "catalogue": "missing.csv"}), "unknown_file", "missing.csv"),
        (
            json!({"type": "Catalogue", "catalogue": "sources.csv", "file_id": 9}),
            "unknown_file",
            "file_id 9",
        ),
        (json!({"type": "Catalogue"}), "bad_field", "catalogue"),
        (
            json!({"type": "Catalogue", "catalogue": "sources.csv", "rest_frequency": 0}),
            "bad_field",
            "rest_frequency 0 is not a positive frequency",
        ),
    ] {
        let frames = harness.reply(request.clone());
        let (last, _) = frames.last().unwrap();
        assert_eq!(last["type"], "Error", "{request}: {last}");
        assert_eq!(last["code"], code, "{request}: {last}");
        assert!(last["message"].as_str().unwrap().contains(says), "{request}: {last}");
    }
    // An unknown unit rejects each row that needs it, with its line.
    let frames = harness.reply(json!({"type": "Catalogue", "catalogue": "units.csv"}));
    let reply = &frames[0].0;
    assert_eq!(reply["rejected"][0]["line"], 2, "{reply}");
    assert!(
        reply["rejected"][0]["reason"].as_str().unwrap().contains("unknown frequency unit"),
        "{reply}"
    );

    // A frame column: ICRS and FK5 placed alike; galactic in this equatorial cube, B1950, an
    // unknown frame and an empty field each rejected with their line and why.
    std::fs::write(
        harness.dir.path().join("frames.csv"),
        "name,ra,dec,freq [GHz],frame\na,180,-30,1.4202,ICRS\nb,180,-30,1.4202,fk5\n\
         c,180,-30,1.4202,galactic\nd,180,-30,1.4202,B1950\ne,180,-30,1.4202,supergalactic\n\
         f,180,-30,1.4202,\n",
    )
    .unwrap();
    let frames = harness.reply(json!({"type": "Catalogue", "catalogue": "frames.csv"}));
    let reply = &frames[0].0;
    let lines = |key: &str| -> Vec<u64> {
        reply[key].as_array().unwrap().iter().map(|r| r["line"].as_u64().unwrap()).collect()
    };
    assert_eq!(lines("sources"), [2, 3], "{reply}");
    assert_eq!(lines("rejected"), [4, 5, 6, 7], "{reply}");
    for (row, says) in reply["rejected"].as_array().unwrap().iter().zip([
        "a galactic position in an equatorial cube",
        "B1950 positions are not precessed",
        "unknown frame \"supergalactic\"",
        "no frame field",
    ]) {
        assert!(row["reason"].as_str().unwrap().contains(says), "{row}");
    }

    // Huge catalogues: the first rows are placed (or rejected), the rest not read, and said.
    let mut many = String::from("name,ra,dec,freq [GHz]\n");
    for i in 0..100_003 {
        many += &format!("s{i},0.0,0.0,1.0\n");
    }
    std::fs::write(harness.dir.path().join("many.csv"), many).unwrap();
    let frames = harness.reply(json!({"type": "Catalogue", "catalogue": "many.csv"}));
    let reply = &frames[0].0;
    let read =
        reply["sources"].as_array().unwrap().len() + reply["rejected"].as_array().unwrap().len();
    assert_eq!(read, 100_000, "{}", reply["truncated"]);
    assert_eq!(reply["rejected"].as_array().unwrap().last().unwrap()["line"], 100_001);
    assert!(
        reply["truncated"].as_str().unwrap().contains("first 100000 rows"),
        "{}",
        reply["truncated"]
    );
    let name = "n".repeat(400);
    let row = format!("{name},0.0,0.0,1.0\n");
    let rows = (17 << 20) / row.len();
    let big = format!("name,ra,dec,freq [GHz]\n{}", row.repeat(rows));
    std::fs::write(harness.dir.path().join("big.csv"), big).unwrap();
    let frames = harness.reply(json!({"type": "Catalogue", "catalogue": "big.csv"}));
    let reply = &frames[0].0;
    let read =
        reply["sources"].as_array().unwrap().len() + reply["rejected"].as_array().unwrap().len();
    assert!(read > 30_000 && read < rows, "{read} of {rows}");
    let said = reply["truncated"].as_str().unwrap();
    assert!(said.contains("first 16 MiB") && said.contains(&format!("({read} rows)")), "{said}");
    // The sources list, whole-file refusals aside, is unchanged by the bound (sources.csv).
    let frames = harness.reply(json!({"type": "Catalogue", "catalogue": "sources.csv"}));
    assert!(frames[0].0["truncated"].is_null());
}
