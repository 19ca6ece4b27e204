//! The HDF5 side of the converter: the write queue, staged pyramid levels, the temporary output
//! file, and attribute and small-dataset helpers that write exactly what fits2idia writes.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;

use ndarray::{s, Array3, ArrayView3, Axis};

use crate::error::{invalid, CubeError, Hdf5Context, Result};
use crate::geometry::Shape3;
use crate::level::Level;

/// A unit of work for the writer thread.
type WriteJob = Box<dyn FnOnce() -> Result<()> + Send>;

/// HDF5 writes run on one thread of their own, in submission order, so the next slab is read
/// and reduced while this one is written. At most `depth` jobs wait, which bounds the memory
/// their buffers hold. The first failure stops the thread; it is reported by the next
/// [`WriteQueue::submit`] or by [`WriteQueue::finish`].
pub(super) struct WriteQueue {
    jobs: Option<SyncSender<WriteJob>>,
    worker: Option<JoinHandle<Result<()>>>,
}

impl WriteQueue {
    pub(super) fn new(depth: usize) -> Self {
        let (jobs, receiver) = sync_channel::<WriteJob>(depth);
        let worker = std::thread::Builder::new()
            .name("cvol-hdf5-writer".into())
            .spawn(move || {
                for job in receiver {
                    job()?;
                }
                Ok(())
            })
            .expect("spawn the HDF5 writer thread");
        Self { jobs: Some(jobs), worker: Some(worker) }
    }

    pub(super) fn submit(
        &mut self,
        job: impl FnOnce() -> Result<()> + Send + 'static,
    ) -> Result<()> {
        let sent = self.jobs.as_ref().expect("not finished").send(Box::new(job));
        match sent {
            Ok(()) => Ok(()),
            // The worker stopped on an error: report that error.
            Err(_) => self.finish(),
        }
    }

    pub(super) fn finish(&mut self) -> Result<()> {
        drop(self.jobs.take());
        match self.worker.take() {
            Some(worker) => worker.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
            None => Ok(()),
        }
    }
}

impl Drop for WriteQueue {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// Writes `values` (`[z][y][x]`) at `start` (`[z, y, x]`) of a 3-D dataset, or of the first
/// Stokes plane of a 4-D one.
pub(super) fn write_box(
    dataset: &hdf5::Dataset,
    values: ArrayView3<f32>,
    start: [usize; 3],
    path: &Path,
) -> Result<()> {
    let (nz, ny, nx) = values.dim();
    let [z, y, x] = start;
    let values = values.as_standard_layout();
    let written = if dataset.ndim() == 4 {
        dataset.write_slice(&values, s![0, z..z + nz, y..y + ny, x..x + nx])
    } else {
        dataset.write_slice(&values, s![z..z + nz, y..y + ny, x..x + nx])
    };
    written.in_file(path)
}

/// A pyramid level being written: whole 64-voxel slices along one axis are gathered before a
/// write, so every 64³ chunk is written once, whole (a partial chunk would be read back and
/// rewritten by HDF5 on every later touch).
pub(super) struct StagedLevel {
    pub(super) level: Level,
    dataset: hdf5::Dataset,
    shape: Shape3,
    /// 0 to gather along z (channel slabs), 1 to gather along y (row strips).
    axis: usize,
    staging: Array3<f32>,
    staged_from: usize,
    staged: usize,
}

impl StagedLevel {
    pub(super) fn new(level: Level, dataset: hdf5::Dataset, shape: Shape3, axis: usize) -> Self {
        let extent = if axis == 0 { shape.z } else { shape.y };
        let capacity = crate::BRICK_SIZE.min(extent);
        let mut dim = [shape.z, shape.y, shape.x];
        dim[axis] = capacity;
        Self { level, dataset, shape, axis, staging: Array3::zeros(dim), staged_from: 0, staged: 0 }
    }

    fn extent(&self) -> usize {
        if self.axis == 0 {
            self.shape.z
        } else {
            self.shape.y
        }
    }

    /// Appends the next slices (`[z][y][x]`, the staging axis continuing where the last call
    /// stopped), writing through `queue` whenever a chunk's worth is complete.
    pub(super) fn push(
        &mut self,
        slices: ArrayView3<f32>,
        queue: &mut WriteQueue,
        path: &Path,
    ) -> Result<()> {
        let axis = Axis(self.axis);
        let count = slices.len_of(axis);
        let capacity = self.staging.len_of(axis);
        let mut done = 0;
        while done < count {
            let take = (capacity - self.staged).min(count - done);
            self.staging
                .slice_axis_mut(axis, (self.staged..self.staged + take).into())
                .assign(&slices.slice_axis(axis, (done..done + take).into()));
            self.staged += take;
            done += take;
            if self.staged == capacity || self.staged_from + self.staged == self.extent() {
                self.flush(queue, path)?;
            }
        }
        Ok(())
    }

    fn flush(&mut self, queue: &mut WriteQueue, path: &Path) -> Result<()> {
        if self.staged == 0 {
            return Ok(());
        }
        let axis = Axis(self.axis);
        let fresh = Array3::zeros(self.staging.raw_dim());
        let full = std::mem::replace(&mut self.staging, fresh);
        let part = full.slice_axis(axis, (0..self.staged).into()).as_standard_layout().into_owned();
        let mut start = [0, 0, 0];
        start[self.axis] = self.staged_from;
        let (dataset, path) = (self.dataset.clone(), path.to_path_buf());
        queue.submit(move || write_box(&dataset, part.view(), start, &path))?;
        self.staged_from += self.staged;
        self.staged = 0;
        Ok(())
    }

    /// True once every slice of the level has been handed to the queue.
    pub(super) fn is_complete(&self) -> bool {
        self.staged == 0 && self.staged_from == self.extent()
    }
}

/// The temporary file beside the output, removed unless committed.
pub(super) struct TemporaryOutput {
    pub(super) path: PathBuf,
    committed: bool,
}

impl TemporaryOutput {
    pub(super) fn new(output: &Path) -> Result<Self> {
        let name = output
            .file_name()
            .ok_or_else(|| invalid(output, "the output path names no file"))?
            .to_string_lossy();
        let path = output.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        Ok(Self { path, committed: false })
    }

    pub(super) fn commit(mut self, output: &Path) -> Result<u64> {
        std::fs::rename(&self.path, output)
            .map_err(|cause| CubeError::Io { path: output.to_path_buf(), cause })?;
        self.committed = true;
        Ok(std::fs::metadata(output).map(|m| m.len()).unwrap_or(0))
    }
}

impl Drop for TemporaryOutput {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

pub(super) fn scalar_attribute<T: hdf5::H5Type>(
    location: &hdf5::Location,
    name: &str,
    value: T,
    path: &Path,
) -> Result<()> {
    location.new_attr::<T>().create(name).and_then(|attr| attr.write_scalar(&value)).in_file(path)
}

/// A 256-byte NUL-terminated ASCII scalar attribute, byte for byte what fits2idia writes (a
/// padded FixedAscii would be NULLPAD, which some readers show with trailing garbage).
pub(super) fn write_string_attribute(
    location: &hdf5::Location,
    name: &str,
    value: &str,
    path: &Path,
) -> Result<()> {
    use hdf5_sys::h5a::{H5Aclose, H5Acreate2, H5Awrite};
    use hdf5_sys::h5p::H5P_DEFAULT;
    use hdf5_sys::h5s::{H5S_class_t, H5Sclose, H5Screate};
    use hdf5_sys::h5t::{
        H5T_cset_t, H5T_str_t, H5Tclose, H5Tcopy, H5Tset_cset, H5Tset_size, H5Tset_strpad, H5T_C_S1,
    };
    const SIZE: usize = 256;
    let mut buffer = [0u8; SIZE];
    let ascii: Vec<u8> =
        value.bytes().map(|b| if b.is_ascii() { b } else { b'?' }).take(SIZE - 1).collect();
    buffer[..ascii.len()].copy_from_slice(&ascii);
    let name_c = std::ffi::CString::new(name)
        .map_err(|_| invalid(path, format!("attribute name {name:?} has a NUL byte")))?;
    // SAFETY: plain libhdf5 calls under hdf5-metno's lock on ids made here and closed here;
    // `buffer` and `name_c` outlive them and are NUL-terminated.
    let status = hdf5::sync::sync(|| unsafe {
        let string_type = H5Tcopy(*H5T_C_S1);
        H5Tset_size(string_type, SIZE);
        H5Tset_strpad(string_type, H5T_str_t::H5T_STR_NULLTERM);
        H5Tset_cset(string_type, H5T_cset_t::H5T_CSET_ASCII);
        let space = H5Screate(H5S_class_t::H5S_SCALAR);
        let attribute = H5Acreate2(
            location.id(),
            name_c.as_ptr(),
            string_type,
            space,
            H5P_DEFAULT,
            H5P_DEFAULT,
        );
        let status = if attribute < 0 {
            -1
        } else {
            H5Awrite(attribute, string_type, buffer.as_ptr().cast())
        };
        if attribute >= 0 {
            H5Aclose(attribute);
        }
        H5Sclose(space);
        H5Tclose(string_type);
        status
    });
    if status < 0 {
        return Err(invalid(path, format!("could not write attribute {name}")));
    }
    Ok(())
}

pub(super) fn write_array<T: hdf5::H5Type>(
    group: &hdf5::Group,
    name: &str,
    values: &[T],
    dims: &[usize],
    path: &Path,
) -> Result<()> {
    let dataset = group.new_dataset::<T>().shape(dims.to_vec()).create(name).in_file(path)?;
    let array = ndarray::ArrayView::from_shape(ndarray::IxDyn(dims), values).map_err(|_| {
        invalid(path, format!("{name}: {} values do not fill {dims:?}", values.len()))
    })?;
    dataset.write(array).in_file(path)
}
