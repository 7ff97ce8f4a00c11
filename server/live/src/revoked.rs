//! The end of a connection's authority: both WebSockets take it along and close with 1008
//! when it resolves. The server makes it from its token's revocation, so the fan-out needs
//! no store and no token table.

use std::future::Future;
use std::pin::Pin;

/// Resolves when the connection's token is revoked: the connection then closes (1008).
pub type Revoked = Pin<Box<dyn Future<Output = ()> + Send>>;
