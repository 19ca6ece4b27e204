//! Writes the first corpus of each harness into `corpus/<harness>/` (run once; campaigns grow
//! and minimise it): `cargo run -p carta-volume-fuzz --example seeds`.

use std::path::Path;

use cube::fits_writer::FitsSpec;
use cube::synthetic::CubeSpec;
use cube::{HeaderValue, Shape3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let folder = |name: &str| {
        let dir = corpus.join(name);
        std::fs::create_dir_all(&dir).map(|_| dir)
    };

    let requests = folder("request")?;
    let texts = [
        r#"{"type":"FileList","request_id":1}"#,
        r#"{"type":"FileList","directory":"sub"}"#,
        r#"{"type":"FileSelect","request_id":2,"file":"cube.fits"}"#,
        r#"{"type":"FileSelect","file":"../etc/passwd"}"#,
        r#"{"type":"Volume","request_id":3,"level":{"xy":2,"z":1},"binary":true}"#,
        r#"{"type":"Volume","budget_voxels":20000,"crop":[0,40,5,66,0,20],"codec":{"mode":"accuracy_sigma","value":0.5}}"#,
        r#"{"type":"Volume","level":{"xy":1,"z":1},"bricks":[0,1,3],"codec":{"mode":"reversible"}}"#,
        r#"{"type":"Volume","budget_bytes":65536,"codec":{"mode":"precision","value":12}}"#,
        r#"{"type":"Image","request_id":4,"width":64,"height":48,"binary":true,"camera":{"position":[200,-150,120],"focal_point":[35,33,10],"view_up":[0,0,1],"view_angle":30},"transfer_function":{"colors":[[0,0,0,1],[10,1,1,1]],"opacity":[[1,0],[10,0.8]]}}"#,
        r#"{"type":"Image","width":320,"height":240,"format":"png","mode":"mip","crop":[10,60,0,66,2,18],"step":0.5,"camera":{"position":[35,33,300],"focal_point":[35,33,10],"view_up":[0,1,0],"parallel_scale":40},"transfer_function":{"colors":[[0,0,0,1],[10,1,1,1]],"opacity":[[1,0],[10,0.8]],"opacity_unit_distance":2}}"#,
        r#"{"type":"Nope"}"#,
        r#"[1,2,3]"#,
        r#"{"type":"Coordinates","request_id":5,"pixels":[[0,0,0],[31.5,20.25,7],[-1e300,1e300,0]]}"#,
        r#"{"type":"Coordinates","file":"cube.fits","world":[[83.8,-5.4,1.4204e9],[400,95,-1],[83.8,-5.4]]}"#,
        r#"{"type":"Catalogue","catalogue":"sub/../cube.fits","rest_frequency":1.42e9}"#,
        r#"{"type":"Slice","origin":[0,10,0],"u":[1,0,0],"v":[0,0,1],"width":70,"height":21}"#,
        r#"{"type":"Slice","origin":[3.5,-2.25,1e-3],"u":[0.8,0.3,0.1],"v":[-0.2,0.5,0.6],"width":64,"height":48,"binary":false}"#,
        r#"{"type":"Slice","origin":[0,0,0],"u":[1,0,0],"v":[2,0,0],"width":4096,"height":4097}"#,
        r#"{"type":"Spectrum","x":10,"y":12,"channels":[2,9]}"#,
        r#"{"type":"Spectrum","region":{"ellipse":[30,20,8.5,4,37]},"statistic":"max"}"#,
        r#"{"type":"Spectrum","region":{"polygon":[[5,5],[30,30],[30,5],[5,30]]},"statistic":"sum"}"#,
        r#"{"type":"Spectrum","region":{"box":[-5,500,3,3]},"file_id":2}"#,
    ];
    for (index, text) in texts.iter().enumerate() {
        std::fs::write(requests.join(format!("seed-{index:02}.json")), text)?;
    }

    let bricks = folder("brick")?;
    let shape = codec::BrickShape::checked(7, 5, 3)?;
    let mut values: Vec<f32> = (0..shape.voxel_count()).map(|i| (i as f32 * 0.37).sin()).collect();
    values[3] = f32::NAN;
    values[8] = f32::INFINITY;
    values[9] = f32::NEG_INFINITY;
    let mut encoder = codec::Encoder::new();
    for (index, mode) in [
        codec::Mode::Reversible,
        codec::Mode::Precision(10),
        codec::Mode::Accuracy(0.01),
        codec::Mode::Rate(8.0),
    ]
    .into_iter()
    .enumerate()
    {
        let payload = encoder.encode(&values, shape, mode)?;
        std::fs::write(bricks.join(format!("seed-{index}.bin")), &payload)?;
        let json = codec::Payload::parse(&payload)?.to_json();
        std::fs::write(bricks.join(format!("seed-{index}.json")), serde_json::to_vec(&json)?)?;
        let header = serde_json::json!({"type": "Brick", "brick": 0});
        std::fs::write(
            bricks.join(format!("seed-{index}.frame")),
            protocol::messages::binary_frame(&header, &payload),
        )?;
    }

    // SZ3 streams of small bricks (the first three bytes their extents − 1): interpolation,
    // with and without anchors, and the lossless layout.
    let sz3 = folder("sz3")?;
    for (index, (nx, ny, nz, tolerance)) in
        [(7, 5, 3, 0.1), (33, 4, 2, 0.5), (9, 9, 9, 1e-6), (1, 1, 1, 0.5)].into_iter().enumerate()
    {
        let shape = codec::BrickShape::checked(nx, ny, nz)?;
        let values: Vec<f32> =
            (0..shape.voxel_count()).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let codec = codec::Codec { kind: codec::Kind::Sz3, mode: codec::Mode::Accuracy(tolerance) };
        let payload = codec::Payload::parse(&encoder.encode(&values, shape, codec)?)?;
        let mut input = vec![(nx - 1) as u8, (ny - 1) as u8, (nz - 1) as u8];
        input.extend_from_slice(&payload.stream);
        std::fs::write(sz3.join(format!("seed-{index}.bin")), input)?;
    }

    let fits = folder("fits")?;
    let small = Shape3::new(9, 7, 5);
    CubeSpec::radio(small, 1).write_fits(&fits.join("float32.fits"), FitsSpec::float32(vec![]))?;
    let mut integer = FitsSpec::float32(vec![]);
    integer.bitpix = 16;
    integer.bscale = 0.01;
    integer.blank = Some(-32768);
    CubeSpec::radio(small, 2).write_fits(&fits.join("int16-blank.fits"), integer)?;
    let mut extension = FitsSpec::float32(vec![9, 7, 5, 1]);
    extension.in_extension = true;
    extension.bitpix = -64;
    extension.cards = vec![("CTYPE3".into(), HeaderValue::String("FREQ".into()))];
    CubeSpec::radio(small, 3).write_fits(&fits.join("extension-4d.fits"), extension)?;

    let idia = folder("idia")?;
    let source = std::env::temp_dir().join("cvol-seed-source.fits");
    CubeSpec::radio(Shape3::new(11, 9, 6), 4).write_fits(&source, FitsSpec::float32(vec![]))?;
    cube::convert(&source, &idia.join("converted.hdf5"), &cube::ConvertOptions::default())?;
    std::fs::remove_file(&source)?;
    println!("seeds written under {}", corpus.display());
    Ok(())
}
