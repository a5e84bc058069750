//! A request's options from its query string: `long_edge` and the decoder's options by
//! openpifpaf's names (`seed_threshold`, `force-complete-pose`, ...: underscores or hyphens),
//! each over the server's own setting (`pifpaf serve`'s flags). The decoder options are
//! [`DecoderOptions`], so the names and checks are the command line's and Python's.

use pifpaf::decoder::DecoderOptions;
use serde_json::Value;

use crate::ApiError;

/// What one request asks for.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RequestOptions {
    /// Rescale the image's long edge to this many pixels (`None`: as it is).
    pub long_edge: Option<u32>,
    /// The decoder's options.
    pub decoder: DecoderOptions,
}

impl RequestOptions {
    /// The options of a query's `pairs` over `defaults`; the names in `ignored` (another
    /// protocol's parameters) are skipped, any other unknown name is an error.
    pub fn parse(pairs: &[(String, String)], defaults: &RequestOptions, ignored: &[&str]) -> Result<Self, ApiError> {
        let bad = |name: &str, reason: String| ApiError::BadRequest(format!("query option {name}: {reason}"));
        let mut long_edge = defaults.long_edge;
        let Ok(Value::Object(mut decoder)) = serde_json::to_value(&defaults.decoder) else {
            return Err(ApiError::Internal("the decoder options do not serialize to an object".into()));
        };
        for (name, text) in pairs {
            let key = name.replace('-', "_");
            if ignored.contains(&key.as_str()) {
                continue;
            }
            if key == "long_edge" {
                long_edge = match text.as_str() {
                    "" | "none" => None,
                    text => Some(text.parse().map_err(|_| bad(name, format!("{text:?} is not a number of pixels")))?),
                };
                continue;
            }
            let value = match decoder.get(&key) {
                None => return Err(bad(name, "not a decoder option (nor long_edge)".into())),
                Some(Value::Bool(_)) => match text.as_str() {
                    "" | "true" | "1" => Value::Bool(true),
                    "false" | "0" => Value::Bool(false),
                    text => return Err(bad(name, format!("{text:?} is not true or false"))),
                },
                Some(Value::String(_)) => Value::String(text.clone()),
                Some(_) => match text.parse::<f64>() {
                    Ok(number) if number.is_finite() => Value::from(number),
                    _ => return Err(bad(name, format!("{text:?} is not a finite number"))),
                },
            };
            decoder.insert(key, value);
        }
        let decoder = serde_json::from_value(Value::Object(decoder))
            .map_err(|e| ApiError::BadRequest(format!("query options: {e}")))?;
        Ok(Self { long_edge, decoder })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(query: &[(&str, &str)]) -> Vec<(String, String)> {
        query.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
    }

    fn defaults() -> RequestOptions {
        let decoder = DecoderOptions { seed_threshold: 0.4, ..DecoderOptions::default() };
        RequestOptions { long_edge: Some(321), decoder }
    }

    #[test]
    fn options_override_the_servers_defaults() {
        let query = pairs(&[("long-edge", "401"), ("caf_th", "0.2"), ("force-complete-pose", ""), ("pw", "x")]);
        let options = RequestOptions::parse(&query, &defaults(), &["pw"]).unwrap();
        assert_eq!(options.long_edge, Some(401));
        assert_eq!(options.decoder.caf_th, 0.2);
        assert_eq!(options.decoder.seed_threshold, 0.4, "the server's setting stays");
        assert!(options.decoder.force_complete_pose);
        let none =
            RequestOptions::parse(&pairs(&[("long_edge", "none"), ("instance_threshold", "0.1")]), &defaults(), &[]);
        let none = none.unwrap();
        assert_eq!((none.long_edge, none.decoder.instance_threshold), (None, Some(0.1)));
        let method = RequestOptions::parse(&pairs(&[("connection_method", "max")]), &defaults(), &[]).unwrap();
        assert_eq!(method.decoder.connection_method, pifpaf::decoder::ConnectionMethod::Max);
    }

    #[test]
    fn bad_options_name_themselves() {
        for (query, named) in [
            (&[("seed_treshold", "0.1")][..], "seed_treshold"),
            (&[("caf_th", "NaN")][..], "caf_th"),
            (&[("caf_th", "high")][..], "caf_th"),
            (&[("greedy", "maybe")][..], "greedy"),
            (&[("long_edge", "-3")][..], "long_edge"),
            (&[("connection_method", "best")][..], "best"),
        ] {
            let error = RequestOptions::parse(&pairs(query), &defaults(), &[]).unwrap_err();
            assert!(matches!(&error, ApiError::BadRequest(m) if m.contains(named)), "{error}");
        }
    }
}
