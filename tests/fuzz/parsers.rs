//! Every parser of the engine's inputs against mutated copies of real ones.

use super::*;

#[test]
fn every_parser_survives_mutated_inputs() {
    mrgnet::io::read::set_max_input_mib(CAP_MIB);
    let start = Instant::now();
    let mut rng = Rng::new(20261216);
    let mut t = Tally::default();
    let mut per_target: Vec<(&str, usize)> = Vec::new();

    // Weights: the safetensors layer, then the metadata's JSON, then (a sample) the session.
    let name = "fuzz.weights.safetensors";
    let valid = fixture("features_mrgnet_seed0.weights.safetensors");
    let valid_weights = valid.clone();
    let mut parsed_ok = Vec::new();
    let before = t.cases;
    for (what, b) in safetensors_mutations(&mut rng, &valid, 900) {
        let mut ok = false;
        t.case("weights", name, &what, || {
            Weights::from_bytes(name, &b).map_err(|e| e.to_string())?;
            ok = true;
            Ok(())
        });
        if ok && what == "bits flipped" {
            parsed_ok.push(b);
        }
    }
    let (entries, meta) = parts(&valid);
    let json = meta["mrgnet"].clone();
    for i in 0..900 {
        let mut m = meta.clone();
        let what = match i % 3 {
            0 => {
                m.insert("mrgnet".into(), extreme_number(&mut rng, &json));
                "metadata number"
            }
            1 => {
                // A value of the wrong type for a random key.
                let keys = [
                    "\"hidden\": ",
                    "\"kernel\": ",
                    "\"encoder\": ",
                    "\"gestures\": ",
                    "\"causal\": ",
                    "\"left_first_column\": ",
                    "\"sample_rate_hz\": ",
                    "\"normalisation\": ",
                ];
                let k = pick(&mut rng, &keys);
                let v = pick(
                    &mut rng,
                    &["\"x\", ", "[], ", "{}, ", "true, ", "null, ", "[1e999], "],
                );
                m.insert(
                    "mrgnet".into(),
                    json.replacen(k, &format!("{k}{v}\"was\": "), 1),
                );
                "metadata type"
            }
            _ => {
                let b = flip_bits(&mut rng, json.clone().into_bytes(), json.len());
                m.insert("mrgnet".into(), String::from_utf8_lossy(&b).into_owned());
                "metadata bits"
            }
        };
        let b = serialize(&entries, &m);
        let mut ok = false;
        t.case("weights", name, what, || {
            Weights::from_bytes(name, &b).map_err(|e| e.to_string())?;
            ok = true;
            Ok(())
        });
        if ok && what == "metadata number" {
            parsed_ok.push(b);
        }
    }
    // Every numeric field of the metadata at every extreme value, systematically.
    let doc: serde_json::Value = serde_json::from_str(&json).unwrap();
    let mut fields = Vec::new();
    for (section, obj) in [
        ("", &doc),
        ("model", &doc["model"]),
        ("kinematics", &doc["kinematics"]),
    ] {
        for (k, v) in obj.as_object().unwrap() {
            if v.is_number() || (v.is_array() && k != "gestures") {
                fields.push((section, k.clone()));
            }
        }
    }
    for (section, key) in &fields {
        for x in EXTREMES {
            let mut d = doc.clone();
            let slot = if section.is_empty() {
                &mut d
            } else {
                &mut d[*section]
            };
            // Not JSON (NaN, inf): the writer would put it there as a bare word.
            let v: serde_json::Value =
                serde_json::from_str(x).unwrap_or(serde_json::Value::String(x.to_string()));
            slot[key.as_str()] = if slot[key.as_str()].is_array() {
                serde_json::json!([v.clone(), v])
            } else {
                v
            };
            let mut m = meta.clone();
            m.insert("mrgnet".into(), d.to_string());
            let b = serialize(&entries, &m);
            t.case("weights", name, &format!("{section}.{key} = {x}"), || {
                Weights::from_bytes(name, &b)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            });
        }
    }
    // Every list of the metadata at lengths from none to a million, in a file of the newest
    // format (so that every list is read): an error names the file and quotes a few values.
    let mut lists = vec![("", "speeds".to_string()), ("", "gestures".to_string())];
    lists.extend(
        fields
            .iter()
            .filter(|(s, k)| doc[*s].get(k).or(doc.get(k)).is_some_and(|v| v.is_array()))
            .map(|(s, k)| (*s, k.clone())),
    );
    for n in ["left_mean", "left_std", "right_mean", "right_std"] {
        lists.push(("normalisation", n.to_string()));
    }
    for (section, key) in &lists {
        for len in [0usize, 1, 9, 1000, 1_000_000] {
            let mut d = doc.clone();
            d["version"] = serde_json::json!(8);
            d["model"]["zero_delay"] = serde_json::json!(false);
            let slot = if section.is_empty() {
                &mut d
            } else {
                &mut d[*section]
            };
            let one = if key == "gestures" {
                serde_json::json!("G1")
            } else {
                serde_json::json!(1.0)
            };
            slot[key.as_str()] = serde_json::Value::Array(vec![one; len]);
            let mut m = meta.clone();
            m.insert("mrgnet".into(), d.to_string());
            let b = serialize(&entries, &m);
            t.case(
                "weights",
                name,
                &format!("{section}.{key}: a list of {len}"),
                || {
                    Weights::from_bytes(name, &b)
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                },
            );
        }
    }
    // A live model's delay filters (version 9, a zero-delay model): lists from none to a
    // million, and each field of a filter at every extreme value.
    let live = |delays: serde_json::Value| {
        let mut d = doc.clone();
        d["version"] = serde_json::json!(9);
        d["model"]["causal"] = serde_json::json!(true);
        d["model"]["zero_delay"] = serde_json::json!(true);
        d["delays"] = delays;
        let mut m = meta.clone();
        m.insert("mrgnet".into(), d.to_string());
        serialize(&entries, &m)
    };
    let filter = serde_json::json!({"seconds": 0.0, "lookahead": 0, "window": 0, "margin": 0.0});
    for len in [0usize, 1, 9, 1000, 1_000_000] {
        let b = live(serde_json::Value::Array(vec![filter.clone(); len]));
        t.case("weights", name, &format!("delays: a list of {len}"), || {
            Weights::from_bytes(name, &b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
    for key in ["seconds", "lookahead", "window", "margin"] {
        for x in EXTREMES {
            let mut f = filter.clone();
            f[key] = serde_json::from_str(x).unwrap_or(serde_json::Value::String(x.to_string()));
            let b = live(serde_json::json!([f]));
            t.case("weights", name, &format!("delays[0].{key} = {x}"), || {
                Weights::from_bytes(name, &b)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            });
        }
    }
    // Normalisation far from anything trained, though each value is within f32 and every std
    // above the smallest: refused at load, naming the file and the field.
    for (mean, std) in [(1e30, 1e-9), (1e7, 1.0), (-2e6, 1.0), (1.0, 1e-9)] {
        let mut d = doc.clone();
        let arm = d["model"]["arm_dim"].as_u64().unwrap() as usize;
        d["normalisation"]["right_mean"] = serde_json::json!(vec![mean; arm]);
        d["normalisation"]["right_std"] = serde_json::json!(vec![std; arm]);
        let mut m = meta.clone();
        m.insert("mrgnet".into(), d.to_string());
        let b = serialize(&entries, &m);
        let e = Weights::from_bytes(name, &b).err().map(|e| e.to_string());
        assert!(
            e.as_ref()
                .is_some_and(|e| e.contains(name) && e.contains("right_mean[0]")),
            "normalisation mean {mean:e}, std {std:e}: {e:?}"
        );
        t.cases += 1;
    }
    // Files that parse go on to a session (which takes and checks every tensor); sessions
    // are costly on a software adapter, so a sample of them.
    for b in parsed_ok.iter().take(30) {
        t.case("weights session", name, "parsed, then loaded", || {
            let w = Weights::from_bytes(name, b).map_err(|e| e.to_string())?;
            let ctx = Context::new(&ContextOptions::from_env()).map_err(|e| e.to_string())?;
            Session::new(ctx, &w).map(|_| ()).map_err(|e| e.to_string())
        });
    }
    per_target.push(("weights", t.cases - before));

    // Features in the split layout: a trial's [T, D] float16 and its int32 frame numbers.
    let name = "fuzz.features.safetensors";
    let (tt, d) = (20usize, 8usize);
    let feats: Vec<u8> = (0..tt * d)
        .flat_map(|i| half_bits(i as f32 / 7.0).to_le_bytes())
        .collect();
    let frames: Vec<u8> = (0..tt as i32)
        .flat_map(|i| (3 * i + 4).to_le_bytes())
        .collect();
    let valid = serialize(
        &[
            ("Suturing_B001".into(), Dtype::F16, vec![tt, d], feats),
            ("Suturing_B001.frames".into(), Dtype::I32, vec![tt], frames),
        ],
        &HashMap::new(),
    );
    let before = t.cases;
    for (what, b) in safetensors_mutations(&mut rng, &valid, 1000) {
        t.case("features", name, &what, || {
            let f =
                features_from_bytes(name, &b, Some("Suturing_B001")).map_err(|e| e.to_string())?;
            f.expect_dim(d).map_err(|e| e.to_string())
        });
    }
    per_target.push(("features (safetensors)", t.cases - before));

    // Features as .npy.
    let name = "fuzz.features.npy";
    let valid = npy(&[tt, d], &(0..tt * d).map(|i| i as f32).collect::<Vec<_>>());
    let before = t.cases;
    let head_end = valid.len() - tt * d * 4;
    for cut in [0, 6, 8, 9, 10, 11, head_end - 1, head_end, valid.len() - 1] {
        let b = valid[..cut].to_vec();
        t.case("npy", name, "truncated", || {
            npy_from_bytes(name, &b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
    let head = String::from_utf8_lossy(&valid[10..head_end]).into_owned();
    for i in 0..800 {
        let b = match i % 3 {
            0 => flip_bits(&mut rng, valid.clone(), head_end),
            1 => {
                let h = extreme_number(&mut rng, &head);
                npy_with_header(&h, &valid[head_end..])
            }
            _ => {
                let mut b = valid.clone();
                let at = head_end + 4 * below(&mut rng, tt * d);
                b[at..at + 4].copy_from_slice(
                    &pick(&mut rng, &[f32::NAN, f32::INFINITY, f32::MAX]).to_le_bytes(),
                );
                b
            }
        };
        t.case("npy", name, "mutated", || {
            npy_from_bytes(name, &b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
    per_target.push(("features (npy)", t.cases - before));

    // Kinematics: 40 rows of 76 columns, as text and gzip.
    let name = "fuzz.kinematics.txt";
    let text: String = (0..40)
        .map(|r| {
            (0..76)
                .map(|c| format!("{:.6}", (r * 76 + c) as f64 / 100.0 - 3.0))
                .collect::<Vec<_>>()
                .join("   ")
                + "\n"
        })
        .collect();
    let before = t.cases;
    let kin_case = |t: &mut Tally, what: &str, b: Vec<u8>| {
        t.case("kinematics", name, what, || {
            let text = decode_text(name, b).map_err(|e| e.to_string())?;
            parse_kinematics(name, &text, 76)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    };
    for cut in line_cuts(&mut rng, text.as_bytes()) {
        kin_case(&mut t, "truncated", text.as_bytes()[..cut].to_vec());
    }
    for i in 0..1000 {
        let b = match i % 3 {
            0 => extreme_number(&mut rng, &text).into_bytes(),
            1 => odd_encoding(&mut rng, &text),
            _ => flip_bits(&mut rng, text.clone().into_bytes(), text.len()),
        };
        kin_case(&mut t, "mutated text", b);
    }
    let gz = gzip(text.as_bytes());
    for i in 0..300 {
        let b = if i % 2 == 0 {
            flip_bits(&mut rng, gz.clone(), 20)
        } else {
            gz[..below(&mut rng, gz.len())].to_vec()
        };
        kin_case(&mut t, "mutated gzip", b);
    }
    // A gzip bomb: a few hundred KB that inflate past the cap.
    let bomb = gzip(&vec![b'7'; ((CAP_MIB as usize) << 20) * 3]);
    let mut refused = String::new();
    t.case("kinematics", name, "gzip bomb", || {
        let e = decode_text(name, bomb.clone())
            .err()
            .ok_or("a bomb was accepted")?
            .to_string();
        refused = e.clone();
        Err(e)
    });
    assert!(
        refused.contains("larger than the input cap of 16 MiB"),
        "{refused}"
    );
    per_target.push(("kinematics (text, gzip)", t.cases - before));

    // Live lines (`stream --stdin`), cut anywhere: a frame cut off by the end of input is an
    // error naming its line, never a frame.
    let w = Weights::from_bytes("fuzz.weights.safetensors", &valid_weights).unwrap();
    let cols = mrgnet::io::live::columns(&w.meta);
    let line = (0..cols)
        .map(|i| format!("{}.25", i % 7))
        .collect::<Vec<_>>()
        .join(" ");
    let text = format!("{line}\n{line}\n\n{line}\n");
    let before = t.cases;
    for cut_at in line_cuts(&mut rng, text.as_bytes())
        .into_iter()
        .chain(0..text.len())
    {
        let b = &text.as_bytes()[..cut_at];
        let whole = b.is_empty()
            || b.ends_with(b"\n")
            || b.rsplit(|&c| c == b'\n')
                .next()
                .unwrap()
                .iter()
                .all(u8::is_ascii_whitespace);
        let mut frames = 0;
        let mut failed = false;
        t.case("live lines", "stdin", "cut", || {
            let mut r = std::io::Cursor::new(b);
            let (mut n, mut buf) = (0, String::new());
            let result = (|| -> mrgnet::Result<()> {
                while mrgnet::io::live::read_line(&mut r, "stdin", n + 1, &mut buf)? {
                    n += 1;
                    if !buf.trim().is_empty() {
                        mrgnet::io::live::parse_line("stdin", n, &buf, &w.meta)?;
                        frames += 1;
                    }
                }
                Ok(())
            })();
            failed = result.is_err();
            result.map_err(|e| e.to_string())
        });
        assert_eq!(failed, !whole, "cut at {cut_at} ({frames} frames read)");
    }
    per_target.push(("live lines", t.cases - before));

    // Transcriptions, then the labels at sample frames.
    let name = "fuzz.transcription.txt";
    let text = "4 20 G1\n21 40 G2\n41 60 G3\n61 90 G1\n";
    let gestures: Vec<String> = ["G1", "G2", "G3"].iter().map(|s| s.to_string()).collect();
    let before = t.cases;
    let tr_case = |t: &mut Tally, what: &str, b: Vec<u8>| {
        t.case("transcription", name, what, || {
            let text = decode_text(name, b).map_err(|e| e.to_string())?;
            let segs = parse_transcription(name, &text).map_err(|e| e.to_string())?;
            let frames: Vec<usize> = (4..=90).step_by(3).collect();
            labels_at(name, &segs, &frames, &gestures)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    };
    for cut in line_cuts(&mut rng, text.as_bytes()) {
        tr_case(&mut t, "truncated", text.as_bytes()[..cut].to_vec());
    }
    for i in 0..900 {
        let b = match i % 3 {
            0 => extreme_number(&mut rng, text).into_bytes(),
            1 => odd_encoding(&mut rng, text),
            _ => flip_bits(&mut rng, text.as_bytes().to_vec(), text.len()),
        };
        tr_case(&mut t, "mutated", b);
    }
    per_target.push(("transcriptions", t.cases - before));

    // An endless stream is refused at the cap, not read to the end.
    #[cfg(unix)]
    {
        let e = mrgnet::io::read::read_file(std::path::Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("/dev/zero: the file is larger than the input cap"),
            "{e}"
        );
    }

    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "fuzz: {} cases ({} errors) in {secs:.1} s",
        t.cases, t.errors
    );
    for (target, n) in &per_target {
        eprintln!("  {target}: {n}");
    }
    assert!(
        t.defects.is_empty(),
        "{} defects:\n{}",
        t.defects.len(),
        t.defects.join("\n")
    );
}
