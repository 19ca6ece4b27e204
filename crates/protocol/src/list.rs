//! The FileList handler: a folder of the served root, listed.

use crate::error::Result;
use crate::messages;
use crate::session::Session;

impl Session {
    pub(crate) fn file_list(
        &self,
        request: &messages::FileListRequest,
    ) -> Result<messages::FileListReply> {
        let (directory, entries) =
            self.service.root.list(&request.directory, self.service.limits.max_list_entries)?;
        Ok(messages::FileListReply {
            message_type: "FileList",
            request_id: request.request_id,
            directory,
            entries,
        })
    }
}
