//! `hssv completions SHELL` and `hssv man DIR`: the shell completions (clap_complete) and
//! the man pages (clap_mangen), both generated from the parser's own definitions, so they
//! name every subcommand and option the binary accepts. The Debian package installs both.

use crate::exit::CommandError;
use clap::CommandFactory;
use std::path::PathBuf;

/// A shell `hssv completions` writes a script for.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Shell {
    Bash,
    Zsh,
    Fish,
}

/// `hssv completions` options.
#[derive(clap::Args, Debug)]
pub struct CompletionsArgs {
    /// The shell whose completion script to print on stdout.
    #[arg(value_enum)]
    pub shell: Shell,
}

/// `hssv man` options.
#[derive(clap::Args, Debug)]
pub struct ManArgs {
    /// The folder to write the pages into (created when missing).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
}

/// The completion script for a shell.
pub fn completions(args: &CompletionsArgs) -> String {
    let shell = match args.shell {
        Shell::Bash => clap_complete::Shell::Bash,
        Shell::Zsh => clap_complete::Shell::Zsh,
        Shell::Fish => clap_complete::Shell::Fish,
    };
    let mut out = Vec::new();
    clap_complete::generate(shell, &mut crate::Cli::command(), "hssv", &mut out);
    String::from_utf8_lossy(&out).trim_end().to_string()
}

/// Writes `hssv.1` and one page per subcommand (`hssv-serve.1`, `hssv-token-create.1`, …);
/// returns the list of files written.
pub fn man(args: &ManArgs) -> Result<String, CommandError> {
    let io = |e: std::io::Error| CommandError::Environment(format!("{}: {e}", args.dir.display()));
    std::fs::create_dir_all(&args.dir).map_err(io)?;
    let cmd = crate::Cli::command();
    clap_mangen::generate_to(cmd, &args.dir).map_err(io)?;
    let mut names: Vec<String> = std::fs::read_dir(&args.dir)
        .map_err(io)?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("hssv") && n.ends_with(".1"))
        .collect();
    names.sort();
    Ok(format!("{} man pages in {}: {}", names.len(), args.dir.display(), names.join(" ")))
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every command below `cmd`, with its path (`hssv token create`).
    fn walk(cmd: &clap::Command, path: String, out: &mut Vec<(String, clap::Command)>) {
        out.push((path.clone(), cmd.clone()));
        for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
            walk(sub, format!("{path} {}", sub.get_name()), out);
        }
    }

    fn commands() -> Vec<(String, clap::Command)> {
        tree(crate::Cli::command())
    }

    fn tree(mut cmd: clap::Command) -> Vec<(String, clap::Command)> {
        cmd.build();
        let mut out = Vec::new();
        let name = cmd.get_name().to_string();
        walk(&cmd, name, &mut out);
        out
    }

    /// A command or option without help, and a closed list whose rendered help leaves a value out.
    fn problems(all: &[(String, clap::Command)]) -> Vec<String> {
        let mut problems = Vec::new();
        for (i, (path, cmd)) in all.iter().enumerate() {
            if cmd.get_about().is_none() && i > 0 {
                problems.push(format!("{path}: no help"));
            }
            let help = cmd.clone().render_help().to_string();
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if matches!(id, "help" | "version") {
                    continue;
                }
                if arg.get_help().is_none_or(|h| h.to_string().trim().is_empty()) {
                    problems.push(format!("{path} {id}: no help"));
                }
                let flag = matches!(arg.get_action(), clap::ArgAction::SetTrue | clap::ArgAction::SetFalse);
                for value in arg.get_possible_values() {
                    if !flag && !value.is_hide_set() && !help.contains(value.get_name()) {
                        problems.push(format!("{path} {id}: the help does not name '{}'", value.get_name()));
                    }
                }
            }
        }
        problems
    }

    #[test]
    fn every_command_and_option_has_help_and_a_closed_list_names_every_value() {
        let all = commands();
        assert!(all.len() > 25, "the walk sees the whole tree: {}", all.len());
        let problems = problems(&all);
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }

    #[test]
    fn the_walker_finds_an_option_without_help_and_a_list_whose_help_hides_a_value() {
        let values = clap::builder::PossibleValuesParser::new([
            clap::builder::PossibleValue::new("shown"),
            clap::builder::PossibleValue::new("hidden"),
        ]);
        let cmd = clap::Command::new("t").subcommand(
            clap::Command::new("sub").about("a subcommand").arg(clap::Arg::new("bare").long("bare")).arg(
                clap::Arg::new("kind")
                    .long("kind")
                    .help("one kind")
                    .value_parser(values)
                    .hide_possible_values(true),
            ),
        );
        let found = problems(&tree(cmd));
        assert!(found.contains(&"t sub bare: no help".to_string()), "{found:?}");
        assert!(found.iter().any(|p| p.contains("kind") && p.contains("'hidden'")), "{found:?}");
    }

    #[test]
    fn the_closed_lists_offer_the_apis_names() {
        let find = |path: &str, id: &str| -> Vec<String> {
            let (_, cmd) =
                commands().into_iter().find(|(p, _)| p == path).unwrap_or_else(|| panic!("{path}"));
            let arg = cmd.get_arguments().find(|a| a.get_id() == id).unwrap_or_else(|| panic!("{path} {id}"));
            arg.get_possible_values().iter().map(|v| v.get_name().to_string()).collect()
        };
        let names = |all: &[&str]| all.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let statuses: Vec<&str> = api::enums::RunStatus::ALL.iter().map(|s| s.as_str()).collect();
        assert_eq!(find("hssv runs list", "status"), names(&statuses));
        assert!(find("hssv runs list", "status").contains(&"aborted".to_string()));
        let verdicts: Vec<&str> = api::enums::Verdict::ALL.iter().map(|s| s.as_str()).collect();
        assert_eq!(find("hssv runs list", "verdict"), names(&verdicts));
        let roles: Vec<&str> = api::enums::Role::ALL.iter().map(|s| s.as_str()).collect();
        assert_eq!(find("hssv token create", "role"), names(&roles));
        for (path, id) in [("hssv run", "record"), ("hssv submit", "record"), ("hssv regress", "record")] {
            assert_eq!(find(path, id), names(plan::RecordPolicy::NAMES), "{path} --{id}");
        }
        for path in ["hssv run", "hssv submit"] {
            assert_eq!(find(path, "backend"), names(plan::Backend::NAMES), "{path} --backend");
        }
        assert_eq!(find("hssv serve", "log_format"), names(&["text", "json"]));
        assert_eq!(find("hssv completions", "shell"), names(&["bash", "zsh", "fish"]));
    }
}
