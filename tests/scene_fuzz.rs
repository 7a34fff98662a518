//! The scene parser against random scenes built from the schema's own keys (the default
//! scene's, and a volume tool's) with random values: NaN, infinities, huge, negative and
//! zero numbers, wrong types, arrays of the wrong length, missing and unknown keys. It
//! never panics, and a refusal names the key (or the TOML position) at fault.

use proptest::prelude::*;
use rheotouch::Scene;
use toml::Value;

/// The default scene with a volume tool and a point tool added, as a TOML value.
fn base() -> Value {
    let mut text = Scene::default_scene().to_toml();
    text.push_str(
        "\n[[tool]]\nname = \"prism\"\nshape = { kind = \"box\", size = [0.012, 0.01, 0.01] }\n\
         keyframes = [[0.0, 0.106, 0.025, 0.035], [0.25, 0.101, 0.025, 0.035]]\n\
         orientation = [[0.0, 1.0, 0.0, 0.0, 0.0]]\npenalty = \"volume\"\nvoxel = 0.002\n\
         lambda = 2.0e6\nmu = 1.0\n",
    );
    toml::from_str(&text).expect("the base scene parses")
}

/// Every path to a leaf (and to every array and table) of `v`.
fn paths(v: &Value, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(prefix.clone());
    match v {
        Value::Table(t) => {
            for (k, x) in t {
                prefix.push(k.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(format!("#{i}"));
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn slot<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    let mut cur = v;
    for p in path {
        cur = match (cur, p.strip_prefix('#')) {
            (Value::Array(a), Some(i)) => a.get_mut(i.parse::<usize>().ok()?)?,
            (Value::Table(t), None) => t.get_mut(p)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// A random replacement value.
fn value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Float(f64::NAN)),
        Just(Value::Float(f64::INFINITY)),
        Just(Value::Float(f64::NEG_INFINITY)),
        Just(Value::Float(-1.0)),
        Just(Value::Float(0.0)),
        Just(Value::Float(1e300)),
        Just(Value::Float(1e-300)),
        Just(Value::Integer(i64::MAX)),
        Just(Value::Integer(-7)),
        Just(Value::Integer(0)),
        Just(Value::Integer(3)),
        Just(Value::Boolean(true)),
        Just(Value::String("".into())),
        Just(Value::String("nonsense".into())),
        (-1e3f64..1e3).prop_map(Value::Float),
    ];
    leaf.prop_recursive(2, 8, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..7).prop_map(Value::Array),
            prop::collection::btree_map("[a-z_]{1,8}", inner, 0..3)
                .prop_map(|m| Value::Table(m.into_iter().collect())),
        ]
    })
}

#[derive(Debug, Clone)]
enum Edit {
    /// A number of the same type, made bad or extreme (kind 0-8), or an array made
    /// shorter or longer.
    Typed(usize, u8, f64),
    Replace(usize, Value),
    Remove(usize),
    Add(usize, String, Value),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), 0u8..9, -1e3f64..1e3).prop_map(|(i, k, x)| Edit::Typed(i, k, x)),
        2 => (any::<usize>(), value()).prop_map(|(i, v)| Edit::Replace(i, v)),
        1 => any::<usize>().prop_map(Edit::Remove),
        1 => (any::<usize>(), "[a-z_]{1,10}", value()).prop_map(|(i, k, v)| Edit::Add(i, k, v)),
    ]
}

fn apply(v: &mut Value, all: &[Vec<String>], e: &Edit) {
    match e {
        Edit::Typed(i, kind, x) => {
            let Some(s) = slot(v, &all[i % all.len()]) else {
                return;
            };
            match s {
                Value::Float(f) => {
                    *f = [
                        f64::NAN,
                        f64::INFINITY,
                        -*f,
                        0.0,
                        *f * 1e300,
                        *f * 1e-9,
                        *x,
                        -1e-300,
                        *f * 1e6,
                    ][*kind as usize]
                }
                Value::Integer(n) => {
                    *n = [
                        0,
                        -1,
                        i64::MAX,
                        // Saturating: a key mutated twice may already hold i64::MAX.
                        n.saturating_mul(1000),
                        n.saturating_mul(1_000_000),
                        *x as i64,
                        n.saturating_neg(),
                        1,
                        2,
                    ][*kind as usize]
                }
                Value::Array(a) => {
                    if *kind % 2 == 0 {
                        a.truncate(*kind as usize / 2);
                    } else if let Some(last) = a.last().cloned() {
                        a.push(last);
                    }
                }
                _ => {}
            }
        }
        Edit::Replace(i, x) => {
            if let Some(s) = slot(v, &all[i % all.len()]) {
                *s = x.clone();
            }
        }
        Edit::Remove(i) => {
            let p = &all[i % all.len()];
            if let Some((last, parent)) = p.split_last()
                && let Some(s) = slot(v, parent)
            {
                match (s, last.strip_prefix('#')) {
                    (Value::Table(t), None) => {
                        t.remove(last);
                    }
                    (Value::Array(a), Some(k)) => {
                        if let Ok(k) = k.parse::<usize>()
                            && k < a.len()
                        {
                            a.remove(k);
                        }
                    }
                    _ => {}
                }
            }
        }
        Edit::Add(i, k, x) => {
            if let Some(Value::Table(t)) = slot(v, &all[i % all.len()]) {
                t.insert(k.clone(), x.clone());
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 384, ..ProptestConfig::default() })]

    #[test]
    fn random_scenes_are_accepted_or_refused_with_a_key(edits in prop::collection::vec(edit(), 1..4)) {
        let mut v = base();
        let mut all = Vec::new();
        paths(&v, &mut Vec::new(), &mut all);
        for e in &edits {
            apply(&mut v, &all, e);
        }
        // A value TOML cannot write (a table inside an inline array after a scalar, say)
        // is not a scene anyone can hand us: skip it.
        let Ok(text) = toml::to_string(&v) else { return Ok(()) };
        let result = std::panic::catch_unwind(|| Scene::from_toml_str(&text, "fuzz"));
        let Ok(result) = result else {
            panic!("the parser panicked on:\n{text}");
        };
        if let Err(e) = result {
            let msg = e.to_string();
            // Our own messages give numbers compactly (the parser's quote the text as is).
            prop_assert!(
                msg.contains("TOML parse error") || !msg.contains(&"0".repeat(30)),
                "a number with all its digits: {msg}"
            );
            // The key at fault (`object.size`, `tool[1] (prism).voxel`, ...), or the
            // parser's line and column.
            let names_it = msg.contains("invalid scene: ") && msg.split(": ").nth(1).is_some_and(|k| !k.is_empty())
                || msg.contains("line ")
                || msg.contains("TOML parse error")
                || msg.contains("missing field")
                || msg.contains("unknown field")
                || msg.contains("too large");
            prop_assert!(names_it, "vague message {msg:?} for:\n{text}");
        }
    }
}
