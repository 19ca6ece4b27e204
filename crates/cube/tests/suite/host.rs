//! A cube read through a host's image interface (as CARTA's loaders hand one over) against the
//! same cube read from its FITS file: the same levels, bricks, statistics and axes; and the
//! host's failures and its close, each refused with the image's name.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use cube::synthetic::CubeSpec;
use cube::{BrickCache, Cube, Format, HostImage, HostImageInfo, MemoryImage, Region, Shape3};

fn spec() -> CubeSpec {
    // Odd sizes: edge bricks on every axis at every level; NaN outside an ellipse and a NaN
    // channel; an infinite voxel.
    let mut spec = CubeSpec::radio(Shape3::new(83, 70, 45), 7);
    spec.nan_channels = vec![3];
    spec.infinite_voxels = vec![([40, 30, 20], true), ([10, 35, 8], false)];
    spec
}

fn same_values(a: &ndarray::Array3<f32>, b: &ndarray::Array3<f32>) -> bool {
    a.dim() == b.dim() && a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn a_host_image_serves_what_its_file_does() {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec();
    let path = dir.path().join("radio.fits");
    spec.write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let from_file = Cube::open(&path).unwrap();
    let image = MemoryImage::new("radio (from the host)", spec.to_array(), &spec.header_cards());
    let (from_host, _release) = Cube::from_host(Arc::new(image)).unwrap();

    assert_eq!(from_host.format(), Format::Host);
    assert_eq!(from_host.shape(), from_file.shape());
    assert_eq!(from_host.levels(), from_file.levels());
    assert_eq!(from_host.axes(), from_file.axes());
    let (host_stats, file_stats) =
        (from_host.statistics().unwrap(), from_file.statistics().unwrap());
    assert_eq!(host_stats.finite_count, file_stats.finite_count);
    assert_eq!(host_stats.nan_count, file_stats.nan_count);
    assert_eq!(host_stats.infinite_count, file_stats.infinite_count);
    assert_eq!(host_stats.sum, file_stats.sum);
    assert_eq!(host_stats.histogram, file_stats.histogram);
    let cache = BrickCache::new(64 << 20);
    for level in from_file.ladder().levels() {
        let grid = from_file.grid(level).unwrap();
        for id in 0..grid.brick_count() as u32 {
            let id = cube::BrickId(id);
            let (a, b) = (
                from_host.brick(level, id, &cache).unwrap(),
                from_file.brick(level, id, &cache).unwrap(),
            );
            assert!(same_values(&a.values, &b.values), "level {level} brick {}", id.0);
        }
    }
}

#[test]
fn a_closed_host_image_is_never_read_again() {
    struct Counting(MemoryImage, AtomicUsize);
    impl HostImage for Counting {
        fn info(&self) -> HostImageInfo {
            self.0.info()
        }
        fn read(&self, region: &Region, out: &mut [f32]) -> Result<(), String> {
            self.1.fetch_add(1, Ordering::SeqCst);
            self.0.read(region, out)
        }
    }
    let spec = spec();
    let image = Arc::new(Counting(
        MemoryImage::new("moment-0", spec.to_array(), &spec.header_cards()),
        AtomicUsize::new(0),
    ));
    let (cube, release) = Cube::from_host(Arc::clone(&image) as Arc<dyn HostImage>).unwrap();
    let full = cube.shape().full_region();
    cube.read_region(cube::Level::FULL, &full).unwrap();
    let reads = image.1.load(Ordering::SeqCst);
    release.release();
    let error = cube.read_region(cube::Level::FULL, &full).unwrap_err().to_string();
    assert!(error.contains("moment-0") && error.contains("the host closed this image"), "{error}");
    assert_eq!(image.1.load(Ordering::SeqCst), reads, "a closed image was read");
}

#[test]
fn a_host_that_fails_is_named_with_its_reason() {
    struct Failing;
    impl HostImage for Failing {
        fn info(&self) -> HostImageInfo {
            HostImageInfo { name: "residual.image".into(), shape: [20, 10, 5], header: vec![] }
        }
        fn read(&self, _: &Region, _: &mut [f32]) -> Result<(), String> {
            Err("casacore: table is locked".into())
        }
    }
    let (cube, _release) = Cube::from_host(Arc::new(Failing)).unwrap();
    let error = cube.statistics().unwrap_err().to_string();
    assert!(error.contains("residual.image") && error.contains("table is locked"), "{error}");

    struct Empty;
    impl HostImage for Empty {
        fn info(&self) -> HostImageInfo {
            HostImageInfo { name: "empty.im".into(), shape: [20, 0, 5], header: vec![] }
        }
        fn read(&self, _: &Region, _: &mut [f32]) -> Result<(), String> {
            unreachable!("an empty image is refused before any read")
        }
    }
    let error = Cube::from_host(Arc::new(Empty)).unwrap_err().to_string();
    assert!(error.contains("empty.im") && error.contains("empty axis"), "{error}");
}

#[test]
fn folders_casacore_reads_are_named_for_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let casa = dir.path().join("galaxy.image");
    std::fs::create_dir(&casa).unwrap();
    std::fs::write(casa.join("table.dat"), b"").unwrap();
    std::fs::write(casa.join("table.f0"), b"").unwrap();
    let error = Cube::open(&casa).unwrap_err().to_string();
    assert!(error.contains("a CASA image") && error.contains("CARTA"), "{error}");
    let miriad = dir.path().join("galaxy.mir");
    std::fs::create_dir(&miriad).unwrap();
    std::fs::write(miriad.join("header"), b"").unwrap();
    std::fs::write(miriad.join("image"), b"").unwrap();
    let error = Cube::open(&miriad).unwrap_err().to_string();
    assert!(error.contains("a MIRIAD image"), "{error}");
    let error = Cube::open(dir.path()).unwrap_err().to_string();
    assert!(error.contains("a folder, not a file"), "{error}");
}
