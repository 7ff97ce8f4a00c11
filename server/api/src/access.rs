//! Who the caller is, and the operators' tokens.

use crate::{Permission, Role};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Who the token is: name, role, whether the server checks tokens at all, and what the
/// role may do (from the server's policy: the dashboard shows only these controls).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Me {
    pub name: String,
    pub role: Role,
    pub auth: bool,
    #[serde(default)]
    pub permissions: Vec<Permission>,
}

/// A token as listed (never the token itself).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenInfo {
    #[schema(minimum = 1)]
    pub id: i64,
    pub name: String,
    pub role: Role,
    #[schema(format = DateTime)]
    pub created_at: String,
    #[schema(format = DateTime)]
    pub revoked_at: Option<String>,
    #[schema(format = DateTime)]
    pub last_used_at: Option<String>,
}

/// Every token, revoked ones too.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenList {
    pub tokens: Vec<TokenInfo>,
}

/// `POST /api/v1/tokens`: the role, and a name (default `ROLE-XXXXXX`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewToken {
    pub role: Role,
    /// Letters, digits, `-`, `_`, `.`, `@`, with a letter, `.`, `_` or `@` (so it never reads as an id).
    #[schema(pattern = "^[A-Za-z0-9._@-]*[A-Za-z._@][A-Za-z0-9._@-]*$", min_length = 1, max_length = 64)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// A new token: shown this once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenCreated {
    #[serde(flatten)]
    pub info: TokenInfo,
    pub token: String,
}
