//! The images a host opened and registered in a session under its file ids (CARTA's
//! OPEN_FILE/CLOSE_FILE), and which cube a request works on: the image its `file_id` names, or
//! the session's selection.

use std::collections::HashMap;
use std::sync::Arc;

use cube::{Cube, HostImage, Release};
use parking_lot::Mutex;

use super::Session;
use crate::error::{ErrorCode, ProtocolError, Result};
use crate::handlers::{require_selected, Selected};
use crate::messages::{is_file_id, MAX_FILE_ID};

/// The registered images. Its lock is taken alone, or inside the serial lane's, and never held
/// while another is taken.
#[derive(Default)]
pub(super) struct Images(Mutex<HashMap<i64, Registered>>);

pub(super) struct Registered {
    cube: Arc<Cube>,
    release: Release,
    /// Its FileSelect's outcome, once one succeeded.
    selected: Option<Arc<Selected>>,
}

impl Images {
    /// Ends every registered image's reads (the session closed).
    pub(super) fn drain(&self) -> Vec<Registered> {
        self.0.lock().drain().map(|(_, registered)| registered).collect()
    }
}

fn check_id(file_id: i64) -> Result<()> {
    if is_file_id(file_id) {
        Ok(())
    } else {
        Err(ProtocolError::new(
            ErrorCode::BadField,
            format!("file_id {file_id}: a host's file id is from 0 to {MAX_FILE_ID}"),
        ))
    }
}

impl Session {
    /// Registers an image the host opened under its `file_id`, replacing (and closing) one the
    /// id named before, as CARTA reuses a frame's id for the image opened in its place. Reads
    /// only the image's description; levels, bricks and statistics are made from its reads when
    /// asked for, on the plugin's threads.
    pub fn register_image(&self, file_id: i64, image: Arc<dyn HostImage>) -> Result<()> {
        check_id(file_id)?;
        if self.is_closed() {
            return Err(ProtocolError::new(ErrorCode::Internal, "the session is closed"));
        }
        let (cube, release) =
            Cube::from_host(image).map_err(|e| ProtocolError::from(e).for_file_id(file_id))?;
        tracing::debug!(session = self.id, file_id, image = %cube.path().display(), "image registered");
        let replaced = self
            .images
            .0
            .lock()
            .insert(file_id, Registered { cube: Arc::new(cube), release, selected: None });
        if let Some(replaced) = replaced {
            self.forget(replaced);
        }
        // Closed meanwhile (the host registers from its worker threads while the loop closes
        // the connection): the close may have drained the images before this one went in.
        if self.is_closed() {
            if let Some(registered) = self.images.0.lock().remove(&file_id) {
                self.forget(registered);
            }
            return Err(ProtocolError::new(ErrorCode::Internal, "the session is closed"));
        }
        Ok(())
    }

    /// The host closed the image it registered under `file_id`: nothing reads it from now on,
    /// a stream or still under way for it included, and requests naming the id are refused.
    /// False when the id named no image.
    pub fn release_image(&self, file_id: i64) -> bool {
        let removed = self.images.0.lock().remove(&file_id);
        match removed {
            Some(registered) => {
                tracing::debug!(session = self.id, file_id, "image released");
                self.forget(registered);
                true
            }
            None => false,
        }
    }

    /// Ends every registered image's reads and drops what was kept of them (the session
    /// closed).
    pub(super) fn release_images(&self) {
        for registered in self.images.drain() {
            self.forget(registered);
        }
    }

    /// Ends the image's reads, then drops the bricks, levels and prepared volumes only it could
    /// use (the brick cache's and the renderer's; its levels go with the last `Arc` of its
    /// cube). Released before it is forgotten: a read under way that keeps its result after
    /// this forgets it itself (`Cube::brick`, the Image handler).
    fn forget(&self, registered: Registered) {
        registered.release.release();
        let cube = &registered.cube;
        let bricks = cube.forget_bricks(&self.service.bricks);
        let volumes = self.service.forget_rendered(cube.id());
        tracing::debug!(session = self.id, image = %cube.path().display(), bricks, volumes, "released image's caches dropped");
        self.service.estimates.forget(&registered.cube);
        // When it was the session's selection too, requests without an id lose it as well.
        let mut state = self.lanes_selection();
        if state.as_ref().is_some_and(|s| Arc::ptr_eq(&s.cube, &registered.cube)) {
            *state = None;
        }
    }

    /// The cube registered under `file_id` now, if any (for a host's diagnostics and the
    /// tests that count what is kept of it: [`crate::Service::cached_bytes_of`]).
    pub fn registered_cube(&self, file_id: i64) -> Option<Arc<Cube>> {
        self.images.0.lock().get(&file_id).map(|registered| Arc::clone(&registered.cube))
    }

    /// The cube registered under `file_id`, for its FileSelect.
    pub(super) fn host_cube(&self, file_id: i64) -> Result<Arc<Cube>> {
        self.registered(file_id, |registered| Ok(Arc::clone(&registered.cube)))
    }

    /// Keeps a FileSelect's outcome for the requests that name `file_id`, unless the image was
    /// released or replaced meanwhile.
    pub(super) fn keep_selection(&self, file_id: i64, selected: &Arc<Selected>) {
        if let Some(registered) = self.images.0.lock().get_mut(&file_id) {
            if Arc::ptr_eq(&registered.cube, &selected.cube) {
                registered.selected = Some(Arc::clone(selected));
            }
        }
    }

    /// What a request works on: the image its `file_id` names (selected with FileSelect), or
    /// the session's selection.
    pub(super) fn selection(
        &self,
        file_id: Option<i64>,
        current: Option<Arc<Selected>>,
    ) -> Result<Arc<Selected>> {
        let Some(file_id) = file_id else { return require_selected(current) };
        self.registered(file_id, |registered| {
            registered.selected.clone().ok_or_else(|| {
                ProtocolError::new(
                    ErrorCode::NoFileSelected,
                    format!("file_id {file_id}: send FileSelect with it first"),
                )
            })
        })
    }

    fn registered<T>(
        &self,
        file_id: i64,
        then: impl FnOnce(&Registered) -> Result<T>,
    ) -> Result<T> {
        check_id(file_id)?;
        match self.images.0.lock().get(&file_id) {
            Some(registered) => then(registered),
            None => Err(ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("file_id {file_id} names no image open in this session"),
            )),
        }
    }
}
