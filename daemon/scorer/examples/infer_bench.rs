//! Inference time per frame of an ONNX model with tract, single thread and all cores; and, with
//! `--profile`, where the time goes (per optimised node and per op kind).
//!
//! ```text
//! CARGO_TARGET_DIR=/work/target-scorer cargo run --release -p sono-scorer --example infer_bench -- \
//!     [--model models/usqnet.onnx] [--reference models/usqnet-reference.json] [--iters 300] [--profile]
//! ```
//!
//! Inputs are the reference file's preprocessed inputs (the same ones `bench/ort_bench.py`
//! feeds onnxruntime), cycled. Prints one line per configuration: median, p90, p99, mean.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use sono_phantom::{Phantom, Pose, RenderConfig, Renderer};
use sono_scorer::Model;
use tract_onnx::prelude::*;

struct Args {
    model: PathBuf,
    reference: PathBuf,
    iters: usize,
    profile: bool,
}

fn args() -> Args {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut a = Args {
        model: root.join("models/usqnet.onnx"),
        reference: root.join("models/usqnet-reference.json"),
        iters: 300,
        profile: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--model" => a.model = it.next().expect("--model FILE").into(),
            "--reference" => a.reference = it.next().expect("--reference FILE").into(),
            "--iters" => a.iters = it.next().expect("--iters N").parse().expect("a count"),
            "--profile" => a.profile = true,
            other => panic!("unknown argument {other}"),
        }
    }
    a
}

fn summary(label: &str, mut t: Vec<Duration>) {
    t.sort_unstable();
    let q = |p: f64| t[((p * t.len() as f64).ceil() as usize).clamp(1, t.len()) - 1];
    let mean = t.iter().sum::<Duration>() / t.len() as u32;
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "{label:<38} min {:6.3}  p10 {:6.3}  median {:6.3}  p90 {:6.3}  p99 {:6.3}  mean {:6.3} ms  ({} runs)",
        ms(t[0]),
        ms(q(0.1)),
        ms(q(0.5)),
        ms(q(0.9)),
        ms(q(0.99)),
        ms(mean),
        t.len()
    );
}

/// The reference inputs and PyTorch's logits for them (none when the file is missing).
fn reference_inputs(path: &PathBuf, n: usize) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    #[derive(serde::Deserialize)]
    struct Reference {
        inputs: Vec<Vec<f32>>,
        logits: Vec<Vec<f32>>,
    }
    match std::fs::read_to_string(path) {
        Ok(text) => {
            let r: Reference = serde_json::from_str(&text).expect("reference JSON");
            (r.inputs, r.logits)
        }
        Err(_) => {
            eprintln!("{} not readable: using constant inputs", path.display());
            (
                (0..4).map(|i| vec![0.1 * i as f32; n]).collect(),
                Vec::new(),
            )
        }
    }
}

fn main() -> TractResult<()> {
    let a = args();
    let threads_all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut model = Model::load(&a.model, 1)?;
    let (w, h) = model.input_size();
    let (inputs, logits) = reference_inputs(&a.reference, w * h);
    let mut worst = 0.0f32;
    for (input, want) in inputs.iter().zip(&logits) {
        for (g, w) in model.logits_of_input(input)?.iter().zip(want) {
            worst = worst.max((g - w).abs());
        }
    }
    if !logits.is_empty() {
        println!("parity: worst |tract - reference| logit difference {worst:.2e}");
    }
    println!(
        "model {} ({}), input {w}x{h}, {} reference inputs, {threads_all} cores",
        a.model.display(),
        model.sidecar().name,
        inputs.len()
    );
    for threads in [1, threads_all] {
        let mut model = Model::load(&a.model, threads)?;
        for input in inputs.iter().cycle().take(20) {
            model.logits_of_input(input)?;
        }
        let mut times = Vec::with_capacity(a.iters);
        for input in inputs.iter().cycle().take(a.iters) {
            let t0 = Instant::now();
            std::hint::black_box(model.logits_of_input(input)?);
            times.push(t0.elapsed());
        }
        summary(&format!("tract inference, {threads} thread(s)"), times);
    }
    // The whole per-frame cost in the scorer: area resize + normalisation + inference + softmax.
    let phantom = Phantom::random_variant(1234);
    let frame =
        Renderer::new(RenderConfig::default()).render(&phantom, Pose::new(0.075, 0.075), 14.0, 1);
    let mut times = Vec::with_capacity(a.iters);
    for _ in 0..a.iters {
        let t0 = Instant::now();
        std::hint::black_box(model.score_pixels(&frame.pixels, frame.width, frame.height)?);
        times.push(t0.elapsed());
    }
    summary("tract score_pixels 256x256, 1 thread", times);
    if a.profile {
        profile(&a, w, h, &inputs)?;
    }
    Ok(())
}

/// Times every node of the optimised plan over the runs and prints the biggest ones and the
/// totals per op kind.
fn profile(a: &Args, w: usize, h: usize, inputs: &[Vec<f32>]) -> TractResult<()> {
    let drops: &[&[&str]] = &[
        &[],
        &["ConcatThenEinsum"],
        &["ConcatThenEinsum", "PushSliceUp"],
        &["ConcatThenEinsum", "PushSliceUp", "PushSplitDown"],
    ];
    for drop in drops {
        profile_plan(a, w, h, inputs, drop)?;
    }
    Ok(())
}

/// Profiles the plan tract's declutter makes without the passes in `drop` (`[]`: tract's
/// default `into_optimized`; the scorer ships `["ConcatThenEinsum"]`).
fn profile_plan(
    a: &Args,
    w: usize,
    h: usize,
    inputs: &[Vec<f32>],
    drop: &[&str],
) -> TractResult<()> {
    let mut typed = tract_onnx::onnx()
        .model_for_path(&a.model)?
        .with_input_fact(0, f32::fact([1, 1, h, w]).into())?
        .into_typed()?;
    let mut declutter = tract_onnx::tract_core::optim::Optimizer::declutter();
    declutter
        .passes
        .retain(|p| !drop.iter().any(|d| format!("{p:?}").starts_with(d)));
    declutter.optimize(&mut typed)?;
    typed.optimize()?;
    println!("\n=== plan: declutter without {drop:?} ===");
    let plan = typed.clone().into_runnable()?;
    let mut state = plan.spawn()?;
    let tensors: Vec<Tensor> = inputs
        .iter()
        .map(|i| Tensor::from_shape(&[1, 1, h, w], i))
        .collect::<TractResult<_>>()?;
    let mut times = Vec::with_capacity(a.iters);
    for t in tensors.iter().cycle().take(a.iters + 20) {
        let t0 = Instant::now();
        std::hint::black_box(state.run(tvec!(t.clone().into_tvalue()))?);
        times.push(t0.elapsed());
    }
    summary("this plan, 1 thread (no profiling)", times.split_off(20));
    let mut per_node: BTreeMap<usize, Duration> = BTreeMap::new();
    let mut fastest: BTreeMap<usize, Duration> = BTreeMap::new();
    let runs = a.iters.min(100);
    for input in inputs.iter().cycle().take(runs) {
        let tensor = Tensor::from_shape(&[1, 1, h, w], input)?;
        state.run_plan_with_eval(tvec!(tensor.into_tvalue()), |ctx, op_state, node, input| {
            let t0 = Instant::now();
            let r = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
            let d = t0.elapsed();
            *per_node.entry(node.id).or_default() += d;
            let f = fastest.entry(node.id).or_insert(d);
            *f = (*f).min(d);
            r
        })?;
    }
    let total: Duration = per_node.values().sum();
    let per_run = |d: Duration| d.as_secs_f64() * 1e3 / runs as f64;
    println!(
        "\nprofile: {} nodes in the optimised plan, {:.3} ms per run in node evaluation",
        typed.nodes().len(),
        per_run(total)
    );
    let mut kinds: BTreeMap<String, (Duration, usize)> = BTreeMap::new();
    for (&id, &d) in &per_node {
        let e = kinds
            .entry(typed.node(id).op().name().to_string())
            .or_default();
        e.0 += d;
        e.1 += 1;
    }
    let mut kinds: Vec<_> = kinds.into_iter().collect();
    kinds.sort_by_key(|k| std::cmp::Reverse(k.1.0));
    println!("by op kind:");
    for (kind, (d, n)) in &kinds {
        println!(
            "  {kind:<24} {:7.3} ms  {:5.1} %  ({n} nodes)",
            per_run(*d),
            100.0 * d.as_secs_f64() / total.as_secs_f64()
        );
    }
    // Per network block (the ONNX name's first two path components, e.g. /body/body.3), the sum
    // over its nodes of each node's fastest run: robust to other load on the machine, and
    // comparable with `ort_bench.py --profile`.
    let mut blocks: BTreeMap<String, (Duration, usize)> = BTreeMap::new();
    for (&id, &d) in &fastest {
        let e = blocks.entry(block_of(&typed.node(id).name)).or_default();
        e.0 += d;
        e.1 += 1;
    }
    let fastest_total: Duration = fastest.values().sum();
    println!(
        "by block (sum of per-node fastest runs, {:.3} ms in all):",
        fastest_total.as_secs_f64() * 1e3
    );
    for (block, (d, n)) in &blocks {
        println!(
            "  {block:<16} {:7.3} ms  ({n} nodes)",
            d.as_secs_f64() * 1e3
        );
    }
    let mut nodes: Vec<_> = per_node.into_iter().collect();
    nodes.sort_by_key(|n| std::cmp::Reverse(n.1));
    println!("top nodes:");
    for (id, d) in nodes.iter().take(30) {
        let node = typed.node(*id);
        let out = typed.outlet_fact(OutletId::new(*id, 0))?;
        println!(
            "  {:7.3} ms (fastest {:6.3}) {:5.1} %  #{id} {} [{}] -> {out:?}",
            per_run(*d),
            fastest[id].as_secs_f64() * 1e3,
            100.0 * d.as_secs_f64() / total.as_secs_f64(),
            node.name,
            node.op().name()
        );
        if std::env::var_os("INFO").is_some() {
            for line in node.op().info()? {
                println!("        {line}");
            }
        }
    }
    Ok(())
}

/// The block a node belongs to: `/stem`, `/body/body.3`, `/reduce`, `/pool`, `/head`, or
/// `(other)` for nodes without a path.
fn block_of(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        ["", "body", block, ..] => format!("/body/{block}"),
        ["", top, _, ..] => format!("/{top}"),
        _ => "(other)".to_owned(),
    }
}
