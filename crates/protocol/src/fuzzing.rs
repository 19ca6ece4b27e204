//! Entry points for the fuzz harnesses (`tests/fuzz`): the path a text frame takes through the
//! session, up to the point where work would start, without threads, sockets or a renderer.
//! Not part of the protocol's API; kept here so that the harnesses reach the real code.

use std::sync::Arc;

use cube::{Cube, Region};

use crate::error::Result;
use crate::files::ServedRoot;
use crate::handlers::Selected;
use crate::messages::{self, Request};

/// What a request would do once planned: the bricks a Volume streams, the pixels and level an
/// Image draws, the entries a FileList lists.
#[derive(Debug)]
pub enum Planned {
    /// Entries listed.
    Listed(usize),
    /// The file a FileSelect opens, inside the root.
    Selected(std::path::PathBuf),
    /// A FileStatus (answered from the selection alone).
    Status,
    /// Points a Coordinates request converted (the others `null` with their reasons).
    Converted(usize),
    /// Bricks a Volume streams.
    Bricks(usize),
    /// The finite values of a Slice (sampled when it has at most 256² pixels).
    Sliced(usize),
    /// The channels of a Spectrum (read when its box is small).
    Spectrum(usize),
    /// An Image's pixels and the voxels of its level's crop.
    Frame {
        /// width × height.
        pixels: u64,
        /// Voxels of the crop at the level the view needs.
        voxels: usize,
    },
}

/// Parses `text` and plans it against `root` and the selected `cube` as a session would.
/// Errors are the Error replies the client would get; a panic is a bug.
pub fn plan(text: &str, root: &ServedRoot, cube: &Arc<Cube>) -> Result<Planned> {
    let request = messages::parse(text).map_err(|failure| failure.error)?;
    match request {
        Request::FileList(list) => Ok(Planned::Listed(root.list(&list.directory, 100)?.1.len())),
        Request::FileSelect(select) => {
            if let Some(mask) = &select.mask {
                let path = root.resolve(mask)?;
                assert!(path.starts_with(root.path()), "{path:?} is outside the served root");
            }
            let path = root.resolve(select.file.as_deref().unwrap_or_default())?;
            assert!(path.starts_with(root.path()), "{path:?} is outside the served root");
            Ok(Planned::Selected(path))
        }
        Request::FileStatus(_) => Ok(Planned::Status),
        // A movie's cameras and limits are checked as the handler checks them; its frames are
        // an Image's.
        Request::Movie(movie) => {
            let cameras = crate::handlers::movie::cameras(&movie)?;
            let shape = cube.shape();
            movie.request.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
            Ok(Planned::Frame {
                pixels: movie.request.width as u64
                    * movie.request.height as u64
                    * cameras.len() as u64,
                voxels: 0,
            })
        }
        // The fuzzed selection has no mask: the handler must refuse, saying how to give one.
        Request::Sources(request) => {
            let selected = Selected {
                name: "fuzz".into(),
                cube: Arc::clone(cube),
                noise_sigma: None,
                pass: None,
                mask: None,
            };
            crate::handlers::sources(&selected, &request, &|| false)?;
            unreachable!("Sources without a mask answered")
        }
        Request::Catalogue(catalogue) => {
            let path = root.resolve(&catalogue.catalogue)?;
            assert!(path.starts_with(root.path()), "{path:?} is outside the served root");
            Ok(Planned::Selected(path))
        }
        // Every number a client sends goes through wcslib, the file named or not.
        Request::Coordinates(request) => {
            let reply = crate::handlers::coordinates("fuzz".into(), cube, &request)?;
            Ok(Planned::Converted(
                reply.world.map_or(0, |w| w.len()) + reply.pixels.map_or(0, |p| p.len())
                    - reply.failures.len(),
            ))
        }
        Request::Slice(request) => {
            let plane = crate::handlers::plane_of(&request)?;
            if plane.width * plane.height > 256 * 256 {
                return Ok(Planned::Sliced(0));
            }
            let bricks = cube::BrickCache::new(1 << 26);
            let header = crate::handlers::slice(&bricks, "fuzz".into(), cube, &request)?;
            Ok(Planned::Sliced(header.bytes.len()))
        }
        Request::Spectrum(request) => {
            let bricks = cube::BrickCache::new(1 << 26);
            let reply = crate::handlers::spectrum(&bricks, "fuzz".into(), cube, &request)?;
            Ok(Planned::Spectrum(reply.values.len()))
        }
        Request::Volume(volume) => {
            let noise_sigma =
                cube.statistics()?.histogram.as_ref().and_then(crate::noise::histogram_noise_sigma);
            let selected = Arc::new(Selected {
                name: "fuzz".into(),
                cube: Arc::clone(cube),
                noise_sigma,
                pass: None,
                mask: None,
            });
            let stream = crate::handlers::plan_volume(&volume, selected, 4096)?;
            Ok(Planned::Bricks(stream.brick_count()))
        }
        Request::Image { view: image, .. } => {
            let shape = cube.shape();
            let scene = image.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
            let (xy, z) = render::choose_level(&scene, &cube.ladder().xy, &cube.ladder().z);
            let level = cube::Level::new(xy, z).expect("ladder factors are powers of two");
            cube.check_level(level)?;
            let crop = Region::from_crop(scene.crop.map(|v| v as usize));
            assert!(crop.fits_in(shape) && !crop.is_empty(), "a checked crop leaves the cube");
            let voxels = level.region_from_full(&crop).shape().voxel_count();
            Ok(Planned::Frame { pixels: scene.width as u64 * scene.height as u64, voxels })
        }
    }
}

/// A catalogue file's text as the Catalogue handler reads it: the table, then every field read
/// as an angle (hours and degrees) and as a frequency and a velocity in its column's unit.
/// Errors are the reasons a reply would give; a panic is a bug.
pub fn read_catalogue(text: &str) -> std::result::Result<usize, String> {
    let table = crate::catalogue::parse(text)?;
    let mut read = 0;
    for (_, fields) in &table.rows {
        for (field, column) in fields.iter().zip(&table.columns) {
            read += usize::from(crate::catalogue::angle(field, &column.unit, true).is_ok());
            read += usize::from(crate::catalogue::angle(field, &column.unit, false).is_ok());
            read += usize::from(crate::catalogue::spectral(field, &column.unit, false).is_ok());
            read += usize::from(crate::catalogue::spectral(field, &column.unit, true).is_ok());
        }
    }
    Ok(read)
}
