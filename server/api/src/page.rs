//! Lists come in pages: the items, how many there are in all, and where the next page starts.

use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// `limit` and `offset` of a list (the query string).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PageQuery {
    /// Page size (default 50).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
    /// Items to skip (default 0).
    #[param(minimum = 0, maximum = 9_007_199_254_740_991_i64)]
    pub offset: Option<i64>,
}

macro_rules! page {
    ($(#[$m:meta])* $name:ident, $field:ident, $item:ty) => {
        $(#[$m])*
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
        pub struct $name {
            pub $field: Vec<$item>,
            /// Items in the whole list.
            #[schema(minimum = 0)]
            pub total: i64,
            #[schema(minimum = 1, maximum = 1000)]
            pub limit: i64,
            #[schema(minimum = 0)]
            pub offset: i64,
            /// Where the next page starts; `null` on the last page.
            pub next_offset: Option<i64>,
        }

        impl $name {
            /// A page of `items` out of `total`, taken at `limit`/`offset`.
            pub fn new($field: Vec<$item>, total: i64, limit: i64, offset: i64) -> Self {
                let next = offset + $field.len() as i64;
                Self { $field, total, limit, offset, next_offset: (next < total).then_some(next) }
            }
        }
    };
}

page!(/// A page of runs.
    RunPage, runs, crate::RunSummary);
page!(/// A page of scenarios.
    ScenarioPage, scenarios, crate::Scenario);
page!(/// A page of campaigns (sweeps).
    CampaignPage, campaigns, crate::Campaign);
page!(/// A page of suite runs.
    SuitePage, suites, crate::SuiteSummary);
