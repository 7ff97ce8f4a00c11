//! The crew's notes written while a run flies (docs/sessions.md): whoever takes them (the
//! server) sends each into the run's bounded inbox, and the recorder writes them into the
//! `/notes` channel as `foxglove.Log` messages when it next records a sample. Neither side
//! ever waits: a full inbox refuses the note to the sender, an empty one costs a failed lock.

use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};

/// One note: when it was written (ms since the Unix epoch, its log time), by whom, the text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Note {
    pub at_unix_ms: i64,
    pub author: String,
    pub text: String,
}

/// The receiving end of a run's notes (the recorder's).
#[derive(Clone, Debug)]
pub struct NoteInbox(Arc<Mutex<Receiver<Note>>>);

/// The sending end of a run's notes.
#[derive(Clone, Debug)]
pub struct NoteSender(SyncSender<Note>);

/// A run's inbox for at most `capacity` notes not yet recorded, and its sender.
pub fn note_inbox(capacity: usize) -> (NoteSender, NoteInbox) {
    let (tx, rx) = sync_channel(capacity.max(1));
    (NoteSender(tx), NoteInbox(Arc::new(Mutex::new(rx))))
}

impl NoteSender {
    /// Hands `note` to the recorder without waiting; `false` when its inbox is full or the
    /// run's recording has ended.
    pub fn send(&self, note: Note) -> bool {
        !matches!(self.0.try_send(note), Err(TrySendError::Full(_) | TrySendError::Disconnected(_)))
    }
}

impl NoteInbox {
    /// The next note waiting, if any (never blocks).
    pub fn try_next(&self) -> Option<Note> {
        self.0.try_lock().ok()?.try_recv().ok()
    }
}
