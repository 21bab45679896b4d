//! `promp_rollout._native`: the Python bindings of promp-rollout (PyO3). Thin: every
//! function converts its arguments, calls one library function with the GIL released where
//! it runs long, and converts the result; errors become `PrompRolloutError` carrying the
//! command line's one-line message.

mod arrays;
mod demos;
mod interrupt;
mod promp;
mod reproduce;
mod result;
mod run;
mod sweep;

use promp_rollout::config::{AliasInput, Config, Setting, aliases};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

pyo3::create_exception!(
    promp_rollout,
    PrompRolloutError,
    PyValueError,
    "A bad input or a failed run: the message is the command line's one-line error."
);

/// The library's error as a Python exception.
pub(crate) fn err(e: impl std::fmt::Display) -> PyErr {
    PrompRolloutError::new_err(e.to_string())
}

/// `config` with `system`: a preset's name (by its Python keyword, `"pendulum"`, `"panda"`),
/// a dict shaped like the `[system]` table (a described chain: `{"kind": "chain", "links":
/// [{"mass": 1.0, "length": 0.5, "damping": 0.0}, …]}`; a URDF robot: `{"kind": "urdf",
/// "urdf": PATH}`), merged like `system.KEY` settings, or `None` (the config's own system).
pub(crate) fn with_system(mut c: Config, system: Option<&Bound<'_, PyAny>>) -> PyResult<Config> {
    let Some(system) = system.filter(|s| !s.is_none()) else { return Ok(c) };
    if let Ok(table) = system.cast::<PyDict>() {
        let mut set = Vec::new();
        for (key, value) in table.iter() {
            let key = format!("system.{}", key.extract::<String>()?);
            set.push(Setting::from_json(&key, &json_text(&key, &value)?).map_err(err)?);
        }
        c.set(&set).map_err(err)?;
        return Ok(c);
    }
    let name: String = system.extract().map_err(|_| {
        err("system must be a preset's name, a dict shaped like the [system] table (a described chain or a URDF robot), or None")
    })?;
    // The config's own system by its kind's name (`simulate("chain", …, config={…})`): as it is.
    if c.system.kind.name() == name {
        return Ok(c);
    }
    if name == "chain" || name == "urdf" {
        return Err(err(format!(
            "system={name:?} needs its description: a dict shaped like the [system] table, e.g. \
             {{'kind': 'chain', 'links': [{{'mass': 1.0, 'length': 1.0}}]}} or {{'kind': 'urdf', 'urdf': PATH}}, \
             or config= holding it"
        )));
    }
    let alias = aliases::by_python("system").ok_or_else(|| err("no system alias"))?;
    c.apply_aliases(&[(alias, AliasInput::Json(name.into()))]).map_err(err)?;
    Ok(c)
}

/// `value` as JSON text (`promp_rollout._json.dumps`: NumPy scalars and arrays as the numbers
/// and lists they hold; NaN and infinities refused); `what` names the value in errors.
pub(crate) fn json_text(what: &str, value: &Bound<'_, PyAny>) -> PyResult<String> {
    let py = value.py();
    match py.import("promp_rollout._json")?.call_method1("dumps", (value,)) {
        Ok(text) => text.extract(),
        Err(e) => Err(err(format!("{what}: not a JSON-like value ({})", e.value(py)))),
    }
}

/// A config argument: `None` (the embedded default), a dict shaped like the TOML, or a path
/// to a TOML file; both merge onto the embedded default.
pub(crate) fn load_config(config: Option<&Bound<'_, PyAny>>) -> PyResult<Config> {
    let Some(obj) = config else { return Ok(Config::embedded()) };
    if obj.is_none() {
        return Ok(Config::embedded());
    }
    if obj.cast::<PyDict>().is_ok() {
        let json = json_text("config", obj)?;
        return Config::from_json_str(&json).map_err(err);
    }
    match obj.extract::<PathBuf>() {
        Ok(path) => Config::from_file(&path).map_err(err),
        Err(_) => Err(err("config must be a dict shaped like the TOML, a path to a TOML file, or None")),
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    interrupt::clamp_global_pool();
    m.add("PrompRolloutError", m.py().get_type::<PrompRolloutError>())?;
    // The extension crate's version (python/Cargo.toml), equal to pyproject.toml's (tested).
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<demos::Demos>()?;
    m.add_class::<promp::ProMP>()?;
    m.add_class::<result::Result>()?;
    m.add_class::<sweep::SweepPlan>()?;
    m.add_class::<sweep::SweepLog>()?;
    m.add_function(wrap_pyfunction!(demos::demos, m)?)?;
    m.add_function(wrap_pyfunction!(promp::fit, m)?)?;
    m.add_function(wrap_pyfunction!(run::batch_eval, m)?)?;
    m.add_function(wrap_pyfunction!(run::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::run_point, m)?)?;
    m.add_class::<reproduce::ReproduceLog>()?;
    m.add_function(wrap_pyfunction!(reproduce::reproduce_options, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce::reproduce_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce::reproduce_done, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce::reproduce_run_pair, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce::reproduce_report, m)?)?;
    Ok(())
}
