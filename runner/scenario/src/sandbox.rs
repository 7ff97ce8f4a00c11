//! The sandbox a scenario runs in: Rhai with no file or network access, no `eval`,
//! imports only from the scenario library, and limits on work, depth, size and time.

use rhai::module_resolvers::{DummyModuleResolver, FileModuleResolver};
use rhai::{Dynamic, Engine, EvalAltResult, Module, ModuleResolver, Position, Shared};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Limits of one script run; the defaults stop an endless loop or a runaway
/// allocation well within a second.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptLimits {
    /// Rhai operations (roughly, expression evaluations).
    pub max_operations: u64,
    /// Wall-clock time of the whole run.
    pub max_time: Duration,
    /// Nesting of function calls.
    pub max_call_levels: usize,
    /// Nesting of expressions at the top level and inside functions.
    pub max_expr_depth: usize,
    pub max_function_expr_depth: usize,
    /// Bytes of one string, elements of one array, entries of one map.
    pub max_string_len: usize,
    pub max_array_len: usize,
    pub max_map_len: usize,
    /// Modules imported.
    pub max_modules: usize,
    /// Variables alive at once.
    pub max_variables: usize,
    /// Events in the timeline and points in a sweep (hard caps before validation).
    pub max_events: usize,
    pub max_sweep_points: usize,
    /// Distinct sets of parameter values in a sweep: the script is evaluated once for each.
    pub max_variants: usize,
    /// Bytes the compiling thread may hold at once (enforced where [`crate::memory::Budgeted`]
    /// is the global allocator; `[limits] compile_memory_mb` on the server).
    pub max_memory_bytes: usize,
}

impl Default for ScriptLimits {
    fn default() -> Self {
        Self {
            max_operations: 2_000_000,
            max_time: Duration::from_millis(750),
            max_call_levels: 32,
            max_expr_depth: 64,
            max_function_expr_depth: 32,
            max_string_len: 64 * 1024,
            max_array_len: 4_096,
            max_map_len: 1_000,
            max_modules: 16,
            max_variables: 1_000,
            max_events: 10_000,
            max_sweep_points: 10_000,
            max_variants: 1_000,
            max_memory_bytes: 256 * 1024 * 1024,
        }
    }
}

/// The progress hook's token when the compilation holds more than its memory ceiling.
pub(crate) const MEMORY_LIMIT: &str = "memory limit";

/// A sandboxed engine: standard library only (which has no I/O), print and debug
/// captured into `log`, `eval` disabled, imports from `lib_dir` only.
pub(crate) fn engine(
    limits: &ScriptLimits,
    lib_dir: Option<&Path>,
    log: impl Fn(String) + Send + Sync + Clone + 'static,
) -> Engine {
    let mut e = Engine::new();
    e.disable_symbol("eval");
    e.set_strict_variables(true);
    e.set_fail_on_invalid_map_property(true);
    e.set_max_operations(limits.max_operations);
    e.set_max_call_levels(limits.max_call_levels);
    e.set_max_expr_depths(limits.max_expr_depth, limits.max_function_expr_depth);
    e.set_max_string_size(limits.max_string_len);
    e.set_max_array_size(limits.max_array_len);
    e.set_max_map_size(limits.max_map_len);
    e.set_max_modules(limits.max_modules);
    e.set_max_variables(limits.max_variables);
    let start = Instant::now();
    let (max_time, max_memory) = (limits.max_time, limits.max_memory_bytes);
    e.on_progress(move |ops| {
        if crate::memory::live() > max_memory {
            return Some(Dynamic::from(MEMORY_LIMIT));
        }
        (ops % 256 == 0 && start.elapsed() > max_time).then(|| Dynamic::from("wall-clock limit"))
    });
    let out = log.clone();
    e.on_print(move |s| out(s.to_string()));
    e.on_debug(move |s, _, pos| log(format!("[{pos}] {s}")));
    match lib_dir {
        Some(dir) => e.set_module_resolver(LibResolver::new(dir)),
        None => e.set_module_resolver(DummyModuleResolver::new()),
    };
    e
}

/// Resolves `import "name"` to `<lib>/name.rhai` and refuses any other path.
struct LibResolver {
    root: PathBuf,
    files: FileModuleResolver,
}

impl LibResolver {
    fn new(root: &Path) -> Self {
        let root = root.canonicalize().unwrap_or_else(|_| root.to_path_buf());
        Self { files: FileModuleResolver::new_with_path_and_extension(&root, "rhai"), root }
    }
}

/// Whether an import path is a plain library name: `name` or `group/name`, letters,
/// digits, `_` and `-` only (so no absolute paths, no `..`, no extensions).
pub(crate) fn is_library_name(path: &str) -> bool {
    let path = path.strip_suffix(".rhai").unwrap_or(path);
    !path.is_empty()
        && path.split('/').all(|part| {
            !part.is_empty() && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        })
}

impl ModuleResolver for LibResolver {
    fn resolve(
        &self,
        engine: &Engine,
        source: Option<&str>,
        path: &str,
        pos: Position,
    ) -> Result<Shared<Module>, Box<EvalAltResult>> {
        let refuse = |why: String| Box::new(EvalAltResult::ErrorRuntime(why.into(), pos));
        if !is_library_name(path) {
            return Err(refuse(format!(
                "import \"{path}\" is not allowed: import modules of the scenario library by name, like \"paper\" \
                 (no absolute paths, no '..', no extension)"
            )));
        }
        let name = path.strip_suffix(".rhai").unwrap_or(path);
        let file = self.root.join(format!("{name}.rhai"));
        match file.canonicalize() {
            Ok(real) if real.starts_with(&self.root) => {}
            Ok(_) => return Err(refuse(format!("import \"{path}\" leads outside the scenario library"))),
            Err(_) => {
                return Err(refuse(format!(
                    "import \"{path}\": no module '{name}' in the scenario library ({})",
                    self.root.display()
                )));
            }
        }
        self.files.resolve(engine, source, name, pos)
    }
}
