//! Crossing the boundary: actions in (dicts or arrays, checked), arrays and metric dicts out.

use numpy::ndarray::{Dim, Dimension, IntoDimension};
use numpy::{AllowTypeChange, Element, PyArray, PyArrayLikeDyn, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pyo3::{IntoPyObjectExt, intern};
use uavirs_env::{EpisodeMetrics, SlotMetrics};

/// What each of an agent's action values means (for messages); the horizontal pair is
/// (u_x, u_y), (v, phi) or a heading direction depending on `uav.action_mapping`, and the
/// fifth value exists under `speed_heading` only.
const ACTION_NAMES: [&str; 5] = [
    "I (weight)",
    "h_1 (horizontal)",
    "h_2 (horizontal)",
    "l (climb)",
    "a_v (speed)",
];

/// The PettingZoo name of agent `m`.
pub fn agent_name(m: usize) -> String {
    format!("uav_{m}")
}

/// `uav_<m>` → m, if m < agents and the name is spelt canonically.
pub fn agent_index(name: &str, agents: usize) -> Option<usize> {
    let m: usize = name.strip_prefix("uav_")?.parse().ok()?;
    (m < agents && name.len() == 4 + m.to_string().len()).then_some(m)
}

/// A fresh C-contiguous array of `dims`, filled by `fill` (numpy allocates it zeroed, so nothing
/// uninitialised is ever seen, and Rust allocates nothing).
pub fn new_array<'py, T: Element, D: Dimension>(
    py: Python<'py>,
    dims: impl IntoDimension<Dim = D>,
    fill: impl FnOnce(&mut [T]),
) -> Bound<'py, PyArray<T, D>> {
    let arr = PyArray::<T, D>::zeros(py, dims, false);
    // SAFETY: the array was just created here, is C-contiguous and aligned, and nothing else
    // (Python or Rust) holds a reference to it yet.
    let slice = unsafe { arr.as_slice_mut() }.expect("a fresh array is contiguous");
    fill(slice);
    arr
}

/// Every state row repeated for every agent: `[rows, agents, state_dim]` (each agent observes
/// the whole state, docs/model.md §7).
pub fn replicate_rows<'py>(
    py: Python<'py>,
    states: &[f32],
    rows: usize,
    agents: usize,
    state_dim: usize,
) -> Bound<'py, PyArray<f32, Dim<[usize; 3]>>> {
    new_array(py, [rows, agents, state_dim], |out| {
        for (r, state) in states.chunks_exact(state_dim).enumerate() {
            for m in 0..agents {
                let at = (r * agents + m) * state_dim;
                out[at..at + state_dim].copy_from_slice(state);
            }
        }
    })
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// Any array-like of numbers as float32 (lists, tuples, arrays of any numeric dtype).
pub fn as_f32_array<'py>(
    v: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<PyArrayLikeDyn<'py, f32, AllowTypeChange>> {
    // numpy would turn None into NaN: refuse it as the non-array it is.
    if v.is_none() {
        return Err(PyTypeError::new_err(format!(
            "{what} must be an array of numbers, got None"
        )));
    }
    v.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{what} must be an array of numbers, got {}",
            type_name(v)
        ))
    })
}

/// Copy an array-like of exactly `shape` into `out` (row-major), or say what was wrong.
pub fn copy_shaped(
    v: &Bound<'_, PyAny>,
    shape: &[usize],
    what: &str,
    out: &mut [f32],
) -> PyResult<()> {
    let arr = as_f32_array(v, what)?;
    let view = arr.as_array();
    if view.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{what} has shape {}, expected {}",
            shape_str(view.shape()),
            shape_str(shape)
        )));
    }
    match view.as_slice() {
        Some(s) => out.copy_from_slice(s),
        None => out.iter_mut().zip(view.iter()).for_each(|(o, x)| *o = *x),
    }
    Ok(())
}

pub fn shape_str(s: &[usize]) -> String {
    match s {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            s.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Read one slot's actions of `agents` UAVs into `out` (`agents × action_dim`, its length
/// tells): a dict `{"uav_m": action}` naming every agent exactly once, or one
/// `[agents, action_dim]` array. Refuses unknown or missing agents, wrong shapes and
/// non-finite values.
pub fn read_actions(
    actions: &Bound<'_, PyAny>,
    agents: usize,
    seen: &mut [bool],
    out: &mut [f32],
) -> PyResult<()> {
    let dim = out.len() / agents.max(1);
    if let Ok(dict) = actions.cast::<PyDict>() {
        seen.fill(false);
        for (key, value) in dict.iter() {
            let m = key
                .extract::<&str>()
                .ok()
                .and_then(|k| agent_index(k, agents))
                .ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "unknown agent {} in actions (agents are uav_0 ... uav_{})",
                        key.repr().map(|r| r.to_string()).unwrap_or_default(),
                        agents - 1
                    ))
                })?;
            let what = format!("the action of {}", agent_name(m));
            copy_shaped(&value, &[dim], &what, &mut out[m * dim..(m + 1) * dim])?;
            seen[m] = true;
        }
        if let Some(m) = seen.iter().position(|s| !s) {
            return Err(PyValueError::new_err(format!(
                "no action for agent {}: every live agent acts every slot",
                agent_name(m)
            )));
        }
    } else {
        copy_shaped(actions, &[agents, dim], "actions", out)?;
    }
    check_finite(out, &[agents, dim], "action")
}

/// Refuse NaN and infinities, naming the first offending index and, for actions, the agent
/// and the value's meaning.
pub fn check_finite(values: &[f32], shape: &[usize], what: &str) -> PyResult<()> {
    let Some(i) = values.iter().position(|x| !x.is_finite()) else {
        return Ok(());
    };
    let mut index = vec![0; shape.len()];
    let mut rest = i;
    for (d, &n) in shape.iter().enumerate().rev() {
        index[d] = rest % n;
        rest /= n;
    }
    let at = index
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    let detail = if what == "action" && shape.len() >= 2 {
        let m = index[shape.len() - 2];
        format!(
            " ({} of {})",
            ACTION_NAMES[index[shape.len() - 1]],
            agent_name(m)
        )
    } else {
        String::new()
    };
    Err(PyValueError::new_err(format!(
        "{what} value [{at}]{detail} is {}; values must be finite",
        values[i]
    )))
}

/// The slot metrics of docs/model.md §7 as a dict, plus the 1-based slot just played.
pub fn slot_dict<'py>(
    py: Python<'py>,
    m: &SlotMetrics,
    slot: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(intern!(py, "slot"), slot)?;
    d.set_item(intern!(py, "rate_user"), m.rate_user)?;
    d.set_item(
        intern!(py, "rate_eavesdropper_max"),
        m.rate_eavesdropper_max,
    )?;
    d.set_item(intern!(py, "secrecy_rate"), m.secrecy_rate)?;
    d.set_item(intern!(py, "max_sll"), m.max_sll)?;
    d.set_item(intern!(py, "max_sll_db"), m.max_sll_db)?;
    d.set_item(intern!(py, "energy_j"), m.energy_j)?;
    d.set_item(intern!(py, "boundary_violations"), m.boundary_violations)?;
    d.set_item(intern!(py, "collisions"), m.collisions)?;
    d.set_item(intern!(py, "mean_reward"), m.mean_reward)?;
    Ok(d)
}

/// The finished episode's figures (the fields of `metrics.jsonl` and `uavirs eval`).
pub fn episode_dict<'py>(py: Python<'py>, e: &EpisodeMetrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(intern!(py, "episode"), e.episode)?;
    d.set_item(intern!(py, "slots"), e.slots)?;
    d.set_item(intern!(py, "mean_reward"), e.mean_reward)?;
    d.set_item(intern!(py, "total_reward"), e.total_reward)?;
    d.set_item(intern!(py, "secrecy_rate"), e.secrecy_rate)?;
    d.set_item(intern!(py, "max_sll"), e.max_sll)?;
    d.set_item(intern!(py, "max_sll_db"), e.max_sll_db)?;
    d.set_item(intern!(py, "energy_j"), e.energy_j)?;
    d.set_item(intern!(py, "violations"), e.violations)?;
    Ok(d)
}

/// One `[copies]` array per slot-metric field.
pub fn slot_arrays<'py>(py: Python<'py>, ms: &[SlotMetrics]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let k = ms.len();
    let f64s = |f: fn(&SlotMetrics) -> f64| {
        new_array(py, [k], |o: &mut [f64]| {
            o.iter_mut().zip(ms).for_each(|(o, m)| *o = f(m));
        })
    };
    let u32s = |f: fn(&SlotMetrics) -> u32| {
        new_array(py, [k], |o: &mut [u32]| {
            o.iter_mut().zip(ms).for_each(|(o, m)| *o = f(m));
        })
    };
    d.set_item(intern!(py, "rate_user"), f64s(|m| m.rate_user))?;
    d.set_item(
        intern!(py, "rate_eavesdropper_max"),
        f64s(|m| m.rate_eavesdropper_max),
    )?;
    d.set_item(intern!(py, "secrecy_rate"), f64s(|m| m.secrecy_rate))?;
    d.set_item(intern!(py, "max_sll"), f64s(|m| m.max_sll))?;
    d.set_item(intern!(py, "max_sll_db"), f64s(|m| m.max_sll_db))?;
    d.set_item(intern!(py, "energy_j"), f64s(|m| m.energy_j))?;
    d.set_item(
        intern!(py, "boundary_violations"),
        u32s(|m| m.boundary_violations),
    )?;
    d.set_item(intern!(py, "collisions"), u32s(|m| m.collisions))?;
    d.set_item(intern!(py, "mean_reward"), f64s(|m| m.mean_reward))?;
    Ok(d)
}

/// One `[copies]` array per episode field; copies without a finished episode hold 0.
pub fn episode_arrays<'py>(
    py: Python<'py>,
    eps: &[Option<EpisodeMetrics>],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let k = eps.len();
    let none = EpisodeMetrics::default();
    let get = |i: usize| eps[i].as_ref().unwrap_or(&none);
    macro_rules! field {
        ($name:literal, $t:ty, $f:expr) => {
            d.set_item(
                intern!(py, $name),
                new_array(py, [k], |o: &mut [$t]| {
                    for (i, o) in o.iter_mut().enumerate() {
                        *o = $f(get(i));
                    }
                }),
            )?;
        };
    }
    field!("episode", u64, |e: &EpisodeMetrics| e.episode);
    field!("slots", u32, |e: &EpisodeMetrics| e.slots);
    field!("mean_reward", f64, |e: &EpisodeMetrics| e.mean_reward);
    field!("total_reward", f64, |e: &EpisodeMetrics| e.total_reward);
    field!("secrecy_rate", f64, |e: &EpisodeMetrics| e.secrecy_rate);
    field!("max_sll", f64, |e: &EpisodeMetrics| e.max_sll);
    field!("max_sll_db", f64, |e: &EpisodeMetrics| e.max_sll_db);
    field!("energy_j", f64, |e: &EpisodeMetrics| e.energy_j);
    field!("violations", u32, |e: &EpisodeMetrics| e.violations);
    Ok(d)
}

/// `None` as a Python object (for optional tuple members).
pub fn none(py: Python<'_>) -> PyResult<Py<PyAny>> {
    py.None().into_py_any(py)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_names_parse_only_canonically() {
        assert_eq!(agent_index("uav_0", 8), Some(0));
        assert_eq!(agent_index("uav_7", 8), Some(7));
        assert_eq!(agent_index("uav_8", 8), None);
        assert_eq!(agent_index("uav_01", 8), None);
        assert_eq!(agent_index("uav_-1", 8), None);
        assert_eq!(agent_index("drone_1", 8), None);
        assert_eq!(agent_index("uav_12", 16), Some(12));
        assert_eq!(agent_name(3), "uav_3");
    }

    #[test]
    fn shapes_print_like_numpy() {
        assert_eq!(shape_str(&[4]), "(4,)");
        assert_eq!(shape_str(&[8, 4]), "(8, 4)");
    }
}
