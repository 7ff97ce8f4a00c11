//! The closed lists of the API: run status, verdict, an error's class, where a check's bound came from, role,
//! order, backend, suite status, origin, slot. Each spells itself as the API does (`as_str`) and parses that spelling.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

macro_rules! named {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ToSchema)]
        #[serde(rename_all = "snake_case")]
        #[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
        #[cfg_attr(feature = "clap", value(rename_all = "snake_case"))]
        pub enum $name { $($(#[$vm])* $v),+ }

        impl $name {
            /// Every value, in order.
            pub const ALL: &'static [$name] = &[$($name::$v),+];

            /// The name the API uses.
            pub fn as_str(self) -> &'static str {
                match self { $($name::$v => $s),+ }
            }

            /// Parses the API's name (`None` for anything else).
            pub fn parse(s: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|x| x.as_str() == s)
            }

            /// Every name, comma-separated (for messages).
            pub fn names() -> String {
                Self::ALL.iter().map(|x| x.as_str()).collect::<Vec<_>>().join(", ")
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

named! {
    /// Where a run is in its life. `done` runs carry a verdict; `cancelled` ones may
    /// (`aborted` when stopped while running); `interrupted` ones were running when the
    /// server stopped; `aborted` rig runs were stopped by a safety trip or an operator.
    RunStatus {
        Queued = "queued",
        Running = "running",
        Done = "done",
        Cancelled = "cancelled",
        Interrupted = "interrupted",
        Aborted = "aborted",
    }
}

impl RunStatus {
    /// The statuses a run never leaves.
    pub const FINAL: &'static [RunStatus] = &[Self::Done, Self::Cancelled, Self::Interrupted, Self::Aborted];

    /// The run will not change any more.
    pub fn is_final(self) -> bool {
        Self::FINAL.contains(&self)
    }

    /// A status as the API spells it is final (unknown text is not).
    pub fn is_final_text(s: &str) -> bool {
        Self::parse(s).is_some_and(Self::is_final)
    }
}

named! {
    /// A run's or a check's verdict, lowest severity first.
    Verdict {
        NotSet = "not_set",
        Pass = "pass",
        Inconclusive = "inconclusive",
        Fail = "fail",
        Aborted = "aborted",
        Error = "error",
    }
}

named! {
    /// Whose fault a run's error is (docs/commands.md, the exit codes): the `input`'s (its plan,
    /// vehicle or configuration; exit 2) or the `environment`'s (a rig, socket or folder that
    /// cannot be reached; exit 3).
    ErrorClass {
        Input = "input",
        Environment = "environment",
    }
}

named! {
    /// Where a check's bound came from: the script that wrote it (or changed the envelope), or
    /// an envelope limit's default from the vehicle file, the rig's limits or the built-in value.
    BoundFrom {
        Script = "script",
        Vehicle = "vehicle",
        Rig = "rig",
        BuiltIn = "built_in",
    }
}

named! {
    /// What a token may do: viewer < engineer < operator, each may do what the lower ones
    /// may; `agent` (lowest, so it passes none of their checks) may use the agent protocol
    /// (`/api/v1/agents/…`) and nothing else.
    Role {
        Agent = "agent",
        Viewer = "viewer",
        Engineer = "engineer",
        Operator = "operator",
    }
}

named! {
    /// The order of a list of runs: `desc` newest first, `asc` oldest first.
    Order {
        Desc = "desc",
        Asc = "asc",
    }
}

named! {
    /// Where a run runs: the simulated transducer, the nonlinear model alone, or the rig.
    Backend {
        Sim = "sim",
        Nonlinear = "nonlinear",
        Rig = "rig",
    }
}

named! {
    /// A suite run's state.
    SuiteStatus {
        Running = "running",
        Passed = "passed",
        Failed = "failed",
        Error = "error",
    }
}

named! {
    /// How a judged suite ended (what `hssv regress --server` stores).
    SuiteOutcome {
        Passed = "passed",
        Failed = "failed",
        Error = "error",
    }
}

named! {
    /// What started a suite run.
    SuiteTrigger {
        Schedule = "schedule",
        Manual = "manual",
        Cli = "cli",
    }
}

named! {
    /// Where a vehicle or controller comes from.
    Origin {
        Preset = "preset",
        Uploaded = "uploaded",
        Identified = "identified",
    }
}

named! {
    /// How `hssv serve` writes its log lines to stderr: `text` for a person, `json` (one
    /// object per event, the request and run spans as fields) for Loki or Elasticsearch.
    #[derive(Default)]
    LogFormat {
        #[default]
        Text = "text",
        Json = "json",
    }
}

named! {
    /// The kind of queue slot a run uses: a core for simulation, or the exclusive rig.
    SlotKind {
        Sim = "sim",
        Rig = "rig",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_and_parse() {
        for s in RunStatus::ALL {
            assert_eq!(serde_json::to_value(s).unwrap(), s.as_str());
            assert_eq!(RunStatus::parse(s.as_str()), Some(*s));
        }
        assert_eq!(serde_json::to_value(Verdict::NotSet).unwrap(), "not_set");
        assert!(RunStatus::is_final_text("aborted") && !RunStatus::is_final_text("running"));
        assert!(Role::Operator > Role::Engineer && Role::Engineer > Role::Viewer);
        assert_eq!(Order::parse("up"), None);
    }
}

named! {
    /// An action the dashboard offers only to callers who may take it. `GET /api/v1/me`
    /// lists the caller's, derived from the server's one access policy.
    Permission {
        /// Check a script (`POST /api/v1/validate`).
        Validate = "validate",
        /// Queue simulated runs (`POST /api/v1/runs`).
        Submit = "submit",
        /// Queue runs on the rig.
        SubmitRig = "submit_rig",
        /// Cancel or abort one's own runs.
        CancelOwn = "cancel_own",
        /// Cancel or abort anyone's runs.
        CancelAny = "cancel_any",
        /// Store scenarios.
        UploadScenario = "upload_scenario",
        /// Upload or design controllers.
        UploadController = "upload_controller",
        /// Approve controllers for the rig, or retire them.
        ApproveController = "approve_controller",
        /// Upload or identify vehicles.
        UploadVehicle = "upload_vehicle",
        /// Create and revoke API tokens.
        ManageTokens = "manage_tokens",
        /// Open and close tunnel sessions.
        RunSession = "run_session",
        /// Write notes in a tunnel session.
        WriteNote = "write_note",
    }
}
