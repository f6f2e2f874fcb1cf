//! `starvla-vlm`: run a Qwen-VL snapshot (Qwen3-VL or Qwen2.5-VL) on images and a prompt.
//!
//! ```text
//! starvla-vlm --model DIR --image A.png [--image B.png ...] --prompt TEXT
//!             [--max-new-tokens N] [--dtype f32|bf16] [--backend cpu|wgpu|cuda]
//!             [--dump-hidden OUT.safetensors] [--json]
//! ```
//! `--json` prints `{"input_ids": [...], "generated_ids": [...], "text": "..."}`.
//! `--dump-hidden` writes the prompt's hidden states as `hidden.<i>` (`[1, L, H]` f32; i = 0 the
//! embedding output, i = k the output of decoder layer k before deepstack is added, the last one
//! after the final norm, as HF's `output_hidden_states`) plus `input_ids` (`[1, L]` i64).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use burn::tensor::{DType, TensorData, backend::Backend};
use starvla_core::tensor_io::{HostTensor, to_safetensors_bytes};
use starvla_core::{Error, Result, RgbImage};
use starvla_models::qwen3_vl::generate::{GenerateOptions, eos_token_ids, greedy};
use starvla_models::qwen3_vl::{Precision, Qwen3Vl};

const USAGE: &str = "usage: starvla-vlm --model DIR --image A.png [--image B.png ...] --prompt TEXT \
[--max-new-tokens N] [--dtype f32|bf16] [--backend cpu|wgpu|cuda] [--dump-hidden OUT.safetensors] [--json]";

#[derive(Debug)]
struct Args {
    model: PathBuf,
    images: Vec<PathBuf>,
    prompt: String,
    max_new_tokens: usize,
    precision: Precision,
    backend: String,
    dump_hidden: Option<PathBuf>,
    json: bool,
}

fn parse_args() -> Result<Args> {
    let mut it = std::env::args().skip(1);
    let (mut model, mut images, mut prompt) = (None, Vec::new(), None);
    let mut args = Args {
        model: PathBuf::new(),
        images: Vec::new(),
        prompt: String::new(),
        max_new_tokens: 64,
        precision: Precision::F32,
        backend: "cpu".into(),
        dump_hidden: None,
        json: false,
    };
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| Error::Input(format!("{name} needs a value\n{USAGE}")));
        match flag.as_str() {
            "--model" => model = Some(PathBuf::from(value("--model")?)),
            "--image" => images.push(PathBuf::from(value("--image")?)),
            "--prompt" => prompt = Some(value("--prompt")?),
            "--max-new-tokens" => {
                let v = value("--max-new-tokens")?;
                args.max_new_tokens = v.parse().map_err(|_| Error::Input(format!("--max-new-tokens `{v}` is not a number")))?;
            }
            "--dtype" => args.precision = Precision::parse(&value("--dtype")?)?,
            "--backend" => args.backend = value("--backend")?,
            "--dump-hidden" => args.dump_hidden = Some(PathBuf::from(value("--dump-hidden")?)),
            "--json" => args.json = true,
            "-h" | "--help" => return Err(Error::Input(USAGE.into())),
            other => return Err(Error::Input(format!("unknown argument `{other}`\n{USAGE}"))),
        }
    }
    args.model = model.ok_or_else(|| Error::Input(format!("--model is required\n{USAGE}")))?;
    args.prompt = prompt.ok_or_else(|| Error::Input(format!("--prompt is required\n{USAGE}")))?;
    args.images = images;
    Ok(args)
}

fn read_image(path: &PathBuf) -> Result<RgbImage> {
    let img = image::open(path).map_err(|e| Error::Input(format!("{}: {e}", path.display())))?.to_rgb8();
    RgbImage::new(img.width() as usize, img.height() as usize, img.into_raw())
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn run<B: Backend>(args: &Args, device: B::Device) -> Result<()> {
    let vlm = Qwen3Vl::<B>::from_dir(&args.model, args.precision, &device)?;
    let images = args.images.iter().map(read_image).collect::<Result<Vec<_>>>()?;
    let batch = vlm.prepare(&[(images, args.prompt.clone())])?;
    let input_ids = batch.input_ids[0].clone();
    if let Some(path) = &args.dump_hidden {
        let out = vlm.model.forward(&vlm.config, &batch, true, None)?;
        let mut tensors = BTreeMap::new();
        for (i, h) in out.hidden_states.into_iter().enumerate() {
            let shape = h.dims().to_vec();
            let data = h.cast(DType::F32).into_data().convert_dtype(DType::F32);
            tensors.insert(format!("hidden.{i}"), HostTensor { shape, data });
        }
        let ids: Vec<i64> = input_ids.iter().map(|&x| x as i64).collect();
        let n = ids.len();
        tensors.insert("input_ids".into(), HostTensor { shape: vec![1, n], data: TensorData::new(ids, [1, n]) });
        let bytes = to_safetensors_bytes(&tensors, None)?;
        std::fs::write(path, bytes).map_err(|e| Error::io(path, e))?;
    }
    let opts = GenerateOptions {
        max_new_tokens: args.max_new_tokens,
        eos_token_ids: eos_token_ids(&args.model, vlm.tokenizer.im_end_id)?,
        pad_token_id: vlm.tokenizer.pad_id,
    };
    let generated = greedy(&vlm.model, &vlm.config, &batch, &opts)?.remove(0);
    let text = vlm.tokenizer.decode(&generated)?;
    if args.json {
        let list = |v: &[u32]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ");
        println!("{{\"input_ids\": [{}], \"generated_ids\": [{}], \"text\": {}}}", list(&input_ids), list(&generated), json_string(&text));
    } else {
        println!("{text}");
    }
    Ok(())
}

fn dispatch(args: &Args) -> Result<()> {
    match args.backend.as_str() {
        "cpu" => {
            #[cfg(feature = "ndarray")]
            {
                if args.precision == Precision::Bf16 {
                    return Err(Error::Unsupported("--dtype bf16 is not available on the cpu (ndarray) backend; use --backend cuda".into()));
                }
                run::<burn::backend::NdArray<f32>>(args, Default::default())
            }
            #[cfg(not(feature = "ndarray"))]
            Err(Error::Unsupported("the cpu backend was not compiled in (build with --features ndarray)".into()))
        }
        "wgpu" => {
            #[cfg(feature = "wgpu")]
            {
                if args.precision == Precision::Bf16 {
                    return Err(Error::Unsupported("burn's wgpu backend has no bf16; use --dtype f32".into()));
                }
                run::<burn::backend::Wgpu>(args, Default::default())
            }
            #[cfg(not(feature = "wgpu"))]
            Err(Error::Unsupported("the wgpu backend was not compiled in (build with --features wgpu)".into()))
        }
        "cuda" => {
            #[cfg(feature = "cuda")]
            {
                run::<burn::backend::Cuda>(args, Default::default())
            }
            #[cfg(not(feature = "cuda"))]
            Err(Error::Unsupported("the cuda backend was not compiled in (build with --features cuda)".into()))
        }
        other => Err(Error::Input(format!("unknown --backend `{other}` (cpu, wgpu or cuda)"))),
    }
}

fn main() -> ExitCode {
    match parse_args().and_then(|a| dispatch(&a)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("starvla-vlm: {e}");
            ExitCode::FAILURE
        }
    }
}
