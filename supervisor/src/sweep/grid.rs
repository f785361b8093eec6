//! The grid of a sweep: `--vary FLAG=v1,v2,...` (or a range `FLAG=A..B:N` linear,
//! `FLAG=A..B:log:N` logarithmic) for any experiment flag, and their cartesian product.
//! Pure: text in, axes and combinations out. A value of a list-valued flag (`kd`,
//! `gamma`, explicit `initial-estimate`) writes its entries with `/`: `kd=20,10/20/30`.

use common::config::ConfigError;

/// One varied flag and its values, as the flag takes them on the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The flag without its dashes, e.g. `disturbance`.
    pub flag: String,
    /// Its values (list entries joined by `,` again).
    pub values: Vec<String>,
}

/// Most runs of one sweep without `--yes`.
pub const MAX_RUNS: usize = 10_000;

fn bad(field: &str, value: &str, accepted: &str) -> ConfigError {
    ConfigError { field: field.into(), value: value.into(), accepted: accepted.into() }
}

/// Parses one `--vary` against the flags `known` (without dashes).
pub fn parse_axis(text: &str, known: &[String]) -> Result<Axis, ConfigError> {
    let accepted = "FLAG=v1,v2,... or FLAG=A..B:N or FLAG=A..B:log:N, FLAG an experiment flag without its dashes";
    let Some((flag, spec)) = text.split_once('=') else { return Err(bad("--vary", text, accepted)) };
    let flag = flag.trim().trim_start_matches('-').to_owned();
    if !known.contains(&flag) {
        return Err(bad(
            "--vary",
            text,
            &format!("an experiment flag without its dashes, one of: {}", known.join(", ")),
        ));
    }
    let values = match spec.split_once("..") {
        Some((a, rest)) => range(text, a, rest)?,
        None => spec.split(',').map(|v| v.trim().replace('/', ",")).collect(),
    };
    if values.is_empty() || values.iter().any(String::is_empty) {
        return Err(bad("--vary", text, "a non-empty value for every entry"));
    }
    Ok(Axis { flag, values })
}

/// `A..B:N` (N evenly spaced, both ends included) or `A..B:log:N` (geometric).
fn range(text: &str, a: &str, rest: &str) -> Result<Vec<String>, ConfigError> {
    let accepted = "A..B:N or A..B:log:N with finite A, B, 2 ≤ N ≤ 10000 (log: 0 < A, B)";
    let parts: Vec<&str> = rest.split(':').collect();
    let (b, log, n) = match parts.as_slice() {
        [b, n] => (*b, false, *n),
        [b, "log", n] => (*b, true, *n),
        _ => return Err(bad("--vary", text, accepted)),
    };
    let (a, b, n) = match (a.trim().parse::<f64>(), b.trim().parse::<f64>(), n.trim().parse::<usize>()) {
        (Ok(a), Ok(b), Ok(n)) if a.is_finite() && b.is_finite() && (2..=MAX_RUNS).contains(&n) => (a, b, n),
        _ => return Err(bad("--vary", text, accepted)),
    };
    if log && !(a > 0.0 && b > 0.0) {
        return Err(bad("--vary", text, accepted));
    }
    Ok((0..n)
        .map(|i| {
            let f = i as f64 / (n - 1) as f64;
            let v = if log { (a.ln() + f * (b.ln() - a.ln())).exp() } else { a + f * (b - a) };
            // The ends exactly as written.
            let v = if i == 0 {
                a
            } else if i == n - 1 {
                b
            } else {
                v
            };
            v.to_string()
        })
        .collect())
}

/// Every combination (the first axis varies slowest), refusing a flag varied twice and a
/// product above [`MAX_RUNS`] unless `yes`.
pub fn product(axes: &[Axis], yes: bool) -> Result<Vec<super::Combination>, ConfigError> {
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.flag == a.flag) {
            return Err(bad("--vary", &a.flag, "each flag varied once"));
        }
    }
    let n = axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.values.len())).unwrap_or(usize::MAX);
    if n > MAX_RUNS && !yes {
        return Err(bad("--vary", &format!("{n} runs"), &format!("at most {MAX_RUNS} runs, or --yes")));
    }
    let mut out: Vec<super::Combination> = vec![Vec::new()];
    for a in axes {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                a.values.iter().map(move |v| {
                    let mut c = prefix.clone();
                    c.push((a.flag.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    Ok(out)
}

/// Splits an experiment TOML text whose `[sweep]` table (if any) lists axes: each key an
/// experiment key (`_` or `-`), each value an array of values (an array entry is a list
/// value) or a range string `"A..B:N"` / `"A..B:log:N"`. Returns the experiment without
/// the table and the axes as `--vary` texts.
/// `name` is the file's name, for messages. Axes come in key order (alphabetical).
pub fn split_sweep_table(text: &str, name: &str) -> Result<(common::config::ExperimentArgs, Vec<String>), ConfigError> {
    let accepted = |what: &str| format!("an experiment TOML file with an optional [sweep] table ({what})");
    let mut doc: toml::Table =
        text.parse().map_err(|e: toml::de::Error| bad("--config", name, &accepted(e.message())))?;
    let mut axes = Vec::new();
    if let Some(table) = doc.remove("sweep") {
        let toml::Value::Table(table) = table else {
            return Err(bad("--config [sweep]", &table.to_string(), "a table of axes"));
        };
        let scalar = |v: &toml::Value| match v {
            toml::Value::String(s) => Some(s.clone()),
            toml::Value::Integer(i) => Some(i.to_string()),
            toml::Value::Float(f) => Some(f.to_string()),
            toml::Value::Boolean(b) => Some(b.to_string()),
            _ => None,
        };
        for (key, value) in table {
            let flag = key.replace('_', "-");
            let values = match &value {
                toml::Value::String(range) => Some(range.clone()),
                toml::Value::Array(vs) => vs
                    .iter()
                    .map(|v| match v {
                        toml::Value::Array(list) => {
                            list.iter().map(scalar).collect::<Option<Vec<_>>>().map(|l| l.join("/"))
                        }
                        other => scalar(other),
                    })
                    .collect::<Option<Vec<_>>>()
                    .map(|v| v.join(",")),
                _ => None,
            };
            let Some(values) = values else {
                return Err(bad(
                    &format!("--config [sweep] {key}"),
                    &value.to_string(),
                    "an array of values or a range string",
                ));
            };
            axes.push(format!("{flag}={values}"));
        }
    }
    let rest = toml::to_string(&doc).unwrap_or_default();
    let exp: common::config::ExperimentArgs =
        toml::from_str(&rest).map_err(|e| bad("--config", name, &accepted(&e.message().replace('\n', " "))))?;
    Ok((exp, axes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn known() -> Vec<String> {
        ["disturbance", "controller", "rate", "kd"].map(String::from).to_vec()
    }

    #[test]
    fn lists_ranges_and_list_values() {
        let a = parse_axis("disturbance=0,5,10", &known()).unwrap();
        assert_eq!(a.values, ["0", "5", "10"]);
        assert_eq!(parse_axis("kd=20,10/20/30", &known()).unwrap().values, ["20", "10,20,30"]);
        assert_eq!(parse_axis("disturbance=0..10:3", &known()).unwrap().values, ["0", "5", "10"]);
        let log = parse_axis("rate=100..10000:log:3", &known()).unwrap().values;
        assert_eq!(log[0], "100");
        assert_eq!(log[2], "10000");
        assert!((log[1].parse::<f64>().unwrap() - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn bad_axes_name_what_is_accepted() {
        for text in [
            "nope=1,2",
            "disturbance",
            "disturbance=",
            "disturbance=1,,2",
            "rate=1..10:1",
            "rate=0..10:log:3",
            "rate=a..b:3",
            "rate=1..10:lin:3",
        ] {
            let e = parse_axis(text, &known()).unwrap_err();
            assert_eq!(e.field, "--vary", "{text}");
        }
    }

    #[test]
    fn the_product_is_cartesian_and_bounded() {
        let axes = [
            parse_axis("disturbance=0,10", &known()).unwrap(),
            parse_axis("controller=multi-input,robust,pd", &known()).unwrap(),
        ];
        let p = product(&axes, false).unwrap();
        assert_eq!(p.len(), 6);
        assert_eq!(p[0], [("disturbance".into(), "0".into()), ("controller".into(), "multi-input".into())]);
        assert_eq!(p[5], [("disturbance".into(), "10".into()), ("controller".into(), "pd".into())]);
        let big =
            [parse_axis("rate=1..2:200", &known()).unwrap(), parse_axis("disturbance=0..1:100", &known()).unwrap()];
        assert_eq!(product(&big, false).unwrap_err().field, "--vary");
        assert_eq!(product(&big, true).unwrap().len(), 20_000);
        let twice = [axes[0].clone(), axes[0].clone()];
        assert!(product(&twice, false).is_err());
    }

    #[test]
    fn a_sweep_table_becomes_axes_and_the_rest_the_experiment() {
        let text = "controller = \"robust\"\nduration = 2.0\n[sweep]\ndisturbance = [0, 5.5]\nrate = \"10..1000:log:3\"\nkd = [20, [10, 20, 30]]\n";
        let (exp, axes) = split_sweep_table(text, "exp.toml").unwrap();
        assert_eq!(exp.duration, Some(2.0));
        assert_eq!(axes, ["disturbance=0,5.5", "kd=20,10/20/30", "rate=10..1000:log:3"]);
        assert!(split_sweep_table("[sweep]\nrate = 3\n", "x").unwrap_err().field.contains("[sweep] rate"));
        assert_eq!(split_sweep_table("nonsense = 1\n", "x").unwrap_err().field, "--config");
        assert_eq!(split_sweep_table("= 1", "x").unwrap_err().field, "--config");
    }
}
