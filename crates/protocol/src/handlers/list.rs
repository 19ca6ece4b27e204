//! The FileList handler: a folder of the served root, listed.

use crate::error::Result;
use crate::messages;
use crate::service::Service;

pub(crate) fn file_list(
    service: &Service,
    request: &messages::FileListRequest,
) -> Result<messages::FileListReply> {
    let (directory, entries) =
        service.root.list(&request.directory, service.limits.max_list_entries)?;
    Ok(messages::FileListReply {
        message_type: "FileList",
        request_id: request.request_id,
        directory,
        entries,
    })
}
