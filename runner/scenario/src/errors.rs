//! Rhai's errors turned into messages a controls engineer can act on, each with the
//! line and column in the scenario script.

use crate::api::FUNCTIONS;
use crate::sandbox::ScriptLimits;
use crate::values::type_word;
use rhai::{EvalAltResult, ParseErrorType, Position};

/// What can go wrong compiling a scenario: the script's own mistakes, placed when the
/// compiler knows where, and the model's errors for the files it names.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The script is wrong at a known place (1-based line and column).
    #[error("line {line}, column {column}: {message}")]
    Script { line: usize, column: usize, message: String },
    /// A vehicle, controller or file the script names, or the script's own file, is refused.
    #[error(transparent)]
    Model(#[from] model::Error),
}

/// Shorthand for results of the scenario compiler.
pub type Result<T> = std::result::Result<T, Error>;

/// A mistake of the script with no known place (it names the scenario).
pub(crate) fn config_err(msg: impl Into<String>) -> Error {
    Error::Model(model::error::config_err(msg))
}

/// A script error with its place; `name` names the scenario when no place is known.
pub(crate) fn translate(err: &EvalAltResult, limits: &ScriptLimits, name: &str) -> Error {
    let mut context = Vec::new();
    let (pos, message) = walk(err, limits, &mut context, false);
    let message = if context.is_empty() { message } else { format!("{message} ({})", context.join("; ")) };
    at(pos, message, name)
}

/// An error at a position, or a plain configuration error naming the scenario.
pub(crate) fn at(pos: Position, message: String, name: &str) -> Error {
    match (pos.line(), pos.position()) {
        (Some(line), column) => Error::Script { line, column: column.unwrap_or(1), message },
        (None, _) => config_err(format!("scenario {name}: {message}")),
    }
}

/// Finds the innermost message; the position reported is the innermost one in the
/// script itself (not inside a library module), and the path there goes to `context`.
fn walk(
    err: &EvalAltResult,
    limits: &ScriptLimits,
    context: &mut Vec<String>,
    in_module: bool,
) -> (Position, String) {
    match err {
        EvalAltResult::ErrorInFunctionCall(f, src, inner, pos) => {
            let into_module = in_module || !src.is_empty();
            let (ipos, msg) = walk(inner, limits, context, into_module);
            if into_module {
                let module = module_name(src);
                context.push(format!("in function '{f}' of module '{module}' at {}", place(ipos)));
                (*pos, msg)
            } else {
                context.push(format!("in function '{f}'"));
                (if ipos.is_none() { *pos } else { ipos }, msg)
            }
        }
        EvalAltResult::ErrorInModule(m, inner, pos) => {
            let (ipos, msg) = walk(inner, limits, context, true);
            context.push(format!("while loading module '{}' at {}", module_name(m), place(ipos)));
            (*pos, msg)
        }
        other => (other.position(), message(other, limits)),
    }
}

fn module_name(src: &str) -> String {
    std::path::Path::new(src).file_stem().map_or(src.to_string(), |s| s.to_string_lossy().into_owned())
}

fn place(pos: Position) -> String {
    match (pos.line(), pos.position()) {
        (Some(l), Some(c)) => format!("line {l}, column {c}"),
        (Some(l), None) => format!("line {l}"),
        _ => "an unknown place".into(),
    }
}

/// The message of one (non-nested) error, without its position.
fn message(err: &EvalAltResult, limits: &ScriptLimits) -> String {
    use EvalAltResult as E;
    match err {
        E::ErrorRuntime(v, _) => v.to_string(),
        E::ErrorFunctionNotFound(sig, _) => not_found(sig),
        E::ErrorParsing(p, _) => parse_message(p),
        E::ErrorTooManyOperations(_) => format!(
            "the script did too much work (more than {} operations); is there an endless loop?",
            limits.max_operations
        ),
        E::ErrorTerminated(token, _) if token.to_string() == crate::sandbox::MEMORY_LIMIT => format!(
            "the script holds more than {} MB of memory (the compile's ceiling); is it building an endless list?",
            limits.max_memory_bytes / (1024 * 1024)
        ),
        E::ErrorTerminated(..) => format!(
            "the script ran longer than {} ms; is there an endless loop?",
            limits.max_time.as_millis()
        ),
        E::ErrorStackOverflow(_) => format!(
            "functions call each other more than {} levels deep; is there an endless recursion?",
            limits.max_call_levels
        ),
        E::ErrorDataTooLarge(what, _) => format!(
            "{what} is beyond the scenario sandbox's limit (strings {} bytes, arrays {} items, maps {} entries)",
            limits.max_string_len, limits.max_array_len, limits.max_map_len
        ),
        E::ErrorTooManyModules(_) => format!("more than {} modules imported", limits.max_modules),
        E::ErrorTooManyVariables(_) => format!("more than {} variables at once", limits.max_variables),
        E::ErrorModuleNotFound(m, _) => format!(
            "import \"{m}\": imports are not available here (no scenario library directory is configured)"
        ),
        E::ErrorVariableNotFound(v, _) => format!("unknown variable '{v}'"),
        E::ErrorMismatchDataType(want, got, _) => {
            format!("expected {}, got {}", type_word(want), type_word(got))
        }
        other => {
            let text = other.to_string();
            match text.rfind(" (line ") {
                Some(i) if text.ends_with(')') => text[..i].to_string(),
                _ => text,
            }
        }
    }
}

fn parse_message(p: &ParseErrorType) -> String {
    let text = p.to_string();
    if text.contains("eval") || matches!(p, ParseErrorType::Reserved(s) if s == "eval") {
        return "eval is not allowed in scenarios (a scenario compiles once, to a plan)".into();
    }
    if let ParseErrorType::VariableUndefined(v) = p {
        return format!("unknown variable '{v}'");
    }
    format!("syntax error: {text}")
}

/// "Function not found: hold (f64, f64)" → which forms the function has, or a near name.
fn not_found(sig: &str) -> String {
    let (name, args) = match sig.split_once(" (") {
        Some((n, a)) => (n.trim(), a.trim_end_matches(')')),
        None => (sig.trim(), ""),
    };
    let args: Vec<&str> =
        if args.trim().is_empty() { Vec::new() } else { args.split(", ").map(type_word).collect() };
    let called = format!("{name}({})", args.join(", "));
    let forms: Vec<&str> = FUNCTIONS.iter().filter(|(n, ..)| *n == name).map(|(_, s, _)| *s).collect();
    if !forms.is_empty() {
        return format!("{called} does not match; {name} is called as {}", forms.join(" or "));
    }
    let near: Vec<&str> =
        FUNCTIONS.iter().map(|(n, ..)| *n).filter(|n| edit_distance(n, name) <= 2).collect();
    let mut near = near;
    near.dedup();
    match near.as_slice() {
        [] => format!("unknown function {called}"),
        list => format!("unknown function {called}; did you mean {}?", list.join(" or ")),
    }
}

/// Levenshtein distance, for suggesting a function name.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = if ca == *cb { prev } else { 1 + prev.min(row[j]).min(row[j + 1]) };
            prev = cur;
        }
    }
    row[b.len()]
}
