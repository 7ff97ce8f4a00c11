//! The hssv REST API's request and response types (see this crate's README): the server
//! builds its answers from them and documents their schemas; clients read answers into them.

pub mod access;
pub mod agents;
pub mod enums;
pub mod int;
pub mod live;
pub mod models;
pub mod page;
pub mod problem;
pub mod runs;
pub mod scenarios;
pub mod server;
pub mod sessions;
pub mod suites;

pub use access::*;
pub use enums::*;
pub use live::*;
pub use models::*;
pub use page::*;
pub use problem::*;
pub use runs::*;
pub use scenarios::*;
pub use server::*;
pub use sessions::*;
pub use suites::*;

/// Largest id the API accepts (JSON numbers are exact up to 2^53 − 1).
pub const ID_MAX: i64 = 9_007_199_254_740_991;
/// Default and largest page sizes of lists.
pub const PAGE_DEFAULT: i64 = 50;
pub const PAGE_MAX: i64 = 1000;
/// Largest offset into a list.
pub const OFFSET_MAX: i64 = ID_MAX;
/// Highest |priority| a run may ask for.
pub const PRIORITY_MAX: i64 = 1000;
/// Points of a plotted loop analysis: default, fewest, most (the analysis sweep has 4000).
pub const POINTS_DEFAULT: i64 = 600;
pub const POINTS_MIN: i64 = 2;
pub const POINTS_MAX: i64 = 4000;
/// Longest scenario, vehicle or token name.
pub const NAME_MAX: usize = 100;
/// A scenario's name: letters, digits, `-`, `_`, `.`, not starting with `.`.
pub const SCENARIO_NAME_PATTERN: &str = "^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}$";
/// A token's name: letters, digits, `-`, `_`, `.`, `@`, at least one not a digit.
pub const TOKEN_NAME_PATTERN: &str = "^[A-Za-z0-9._@-]*[A-Za-z._@][A-Za-z0-9._@-]*$";
/// A time: ms since the epoch, a date, or RFC 3339 with seconds and a zone.
pub const TIME_PATTERN: &str = "^(-?[0-9]{1,15}|[0-9]{4}-(0[1-9]|1[0-2])-(0[1-9]|[12][0-9]|3[01])([Tt ]([01][0-9]|2[0-3]):[0-5][0-9]:([0-5][0-9]|60)(\\.[0-9]{1,9})?([Zz]|[+-]([01][0-9]|2[0-3]):[0-5][0-9]))?)$";

/// The schema of an id: an integer from 1 to [`ID_MAX`].
pub fn id_schema() -> utoipa::openapi::schema::Object {
    use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, SchemaFormat, Type};
    ObjectBuilder::new()
        .schema_type(Type::Integer)
        .format(Some(SchemaFormat::KnownFormat(KnownFormat::Int64)))
        .minimum(Some(1))
        .maximum(Some(ID_MAX as f64))
        .build()
}
