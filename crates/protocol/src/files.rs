//! The served root: names from clients resolve inside it or not at all.
//!
//! A name is relative, uses `/` between components, and has no `..`, `.`, empty or absolute
//! component; after that the joined path is canonicalised (symbolic links followed) and must
//! still lie inside the canonical root, so a link pointing out of the root is refused like any
//! other name outside it.

use std::path::{Component, Path, PathBuf};

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::messages::FileEntry;

/// The folder a server serves.
#[derive(Clone, Debug)]
pub struct ServedRoot {
    canonical: PathBuf,
}

impl ServedRoot {
    /// The root at `path`, which must be a folder.
    pub fn new(path: &Path) -> std::io::Result<Self> {
        let canonical = path.canonicalize()?;
        if !canonical.is_dir() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                format!("{} is not a folder", path.display()),
            ));
        }
        Ok(Self { canonical })
    }

    /// The canonical root.
    pub fn path(&self) -> &Path {
        &self.canonical
    }

    /// The path a client's `name` means, checked to lie inside the root. `""` is the root.
    pub fn resolve(&self, name: &str) -> Result<PathBuf> {
        let refuse =
            |why: &str| ProtocolError::new(ErrorCode::UnknownFile, format!("{name:?}: {why}"));
        if name.contains('\0') || name.contains('\\') {
            return Err(refuse("names may not contain NUL or backslashes"));
        }
        if name.len() > 4096 {
            return Err(refuse("the name is longer than 4096 bytes"));
        }
        let relative = Path::new(name);
        for component in relative.components() {
            match component {
                Component::Normal(_) => {}
                Component::CurDir => {}
                _ => return Err(refuse("names are relative to the served folder, without \"..\"")),
            }
        }
        let joined = self.canonical.join(relative);
        let canonical = joined.canonicalize().map_err(|_| refuse("no such file or folder"))?;
        if !canonical.starts_with(&self.canonical) {
            return Err(refuse("no such file or folder"));
        }
        Ok(canonical)
    }

    /// The name of a resolved path relative to the root, with `/` separators.
    pub fn relative_name(&self, path: &Path) -> String {
        path.strip_prefix(&self.canonical)
            .map(|p| p.to_string_lossy().replace(std::path::MAIN_SEPARATOR, "/"))
            .unwrap_or_default()
    }

    /// Replaces the root's absolute path in a message by nothing, so errors name files as the
    /// client does and never reveal where the root lives.
    pub fn redact(&self, message: &str) -> String {
        let root = self.canonical.to_string_lossy();
        message.replace(&format!("{root}/"), "").replace(root.as_ref(), ".")
    }

    /// The folders and cubes in `directory` (a name as [`ServedRoot::resolve`] takes), folders
    /// first, each sorted by name; hidden entries and links out of the root left out. Cubes are
    /// recognised by content. At most `limit` entries.
    pub fn list(&self, directory: &str, limit: usize) -> Result<(String, Vec<FileEntry>)> {
        let folder = self.resolve(directory)?;
        if !folder.is_dir() {
            return Err(ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("{directory:?} is not a folder"),
            ));
        }
        let read = std::fs::read_dir(&folder).map_err(|error| {
            ProtocolError::new(ErrorCode::UnknownFile, format!("{directory:?}: {error}"))
        })?;
        let mut folders = Vec::new();
        let mut files = Vec::new();
        for entry in read.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                continue;
            }
            let Ok(target) = entry.path().canonicalize() else { continue };
            if !target.starts_with(&self.canonical) {
                continue;
            }
            let Ok(metadata) = target.metadata() else { continue };
            if metadata.is_dir() {
                folders.push(FileEntry { name, kind: "directory", format: None, size: None });
            } else if metadata.is_file() {
                if let Ok(format) = cube::detect_format(&target) {
                    files.push(FileEntry {
                        name,
                        kind: "file",
                        format: Some(format.name()),
                        size: Some(metadata.len()),
                    });
                }
            }
            if folders.len() + files.len() > limit {
                return Err(ProtocolError::new(
                    ErrorCode::LimitExceeded,
                    format!("{directory:?} holds more than {limit} entries"),
                ));
            }
        }
        folders.sort_by(|a, b| a.name.cmp(&b.name));
        files.sort_by(|a, b| a.name.cmp(&b.name));
        folders.extend(files);
        Ok((self.relative_name(&folder), folders))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_inside_the_root_only() {
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("secret.fits"), b"x").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        std::fs::write(dir.path().join("sub/a.fits"), b"x").unwrap();
        std::os::unix::fs::symlink(
            outside.path().join("secret.fits"),
            dir.path().join("link.fits"),
        )
        .unwrap();
        std::os::unix::fs::symlink(dir.path().join("sub/a.fits"), dir.path().join("inside.fits"))
            .unwrap();
        let root = ServedRoot::new(dir.path()).unwrap();
        assert!(root.resolve("sub/a.fits").is_ok());
        assert!(root.resolve("./sub/a.fits").is_ok());
        assert!(root.resolve("inside.fits").is_ok());
        assert_eq!(root.resolve("").unwrap(), root.path());
        for bad in [
            "../secret.fits",
            "sub/../../secret.fits",
            "/etc/passwd",
            "link.fits",
            "missing.fits",
            "sub\\a.fits",
            "a\0b",
        ] {
            let error = root.resolve(bad).unwrap_err();
            assert_eq!(error.code, ErrorCode::UnknownFile, "{bad}");
            assert!(!error.message.contains(outside.path().to_str().unwrap()), "{bad}");
        }
        let message = format!("{}/sub/a.fits: broken", root.path().display());
        assert_eq!(root.redact(&message), "sub/a.fits: broken");
    }
}
