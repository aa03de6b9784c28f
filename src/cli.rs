//! Command-line arguments: shared flags and one subcommand per role or tool.

use armada_core::config::ObjectAppearance;
use armada_core::{Config, Task};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "armada",
    version,
    about = "Distributed reinforcement learning for robot manipulation (push-grasp, pick-place)",
    long_about = "Armada runs actors (physics rollouts), a prioritized replay service and a \
learner as processes that talk over Zenoh.\n\nEvery process takes the shared flags below; \
`armada config` prints every configuration key with its default and meaning."
)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
    #[command(subcommand)]
    pub command: Command,
}

/// Flags every subcommand takes.
#[derive(Args, Debug, Clone, Default)]
pub struct CommonArgs {
    /// TOML configuration file (missing keys take their defaults).
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Task: push-grasp or pick-place.
    #[arg(long, global = true, value_name = "TASK")]
    pub task: Option<Task>,
    /// Run id: all Zenoh keys live under armada/<RUN_ID>/.
    #[arg(long, global = true, value_name = "ID")]
    pub run_id: Option<String>,
    /// Folder that holds the run folders.
    #[arg(long, global = true, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Address of the Prometheus /metrics endpoint ("" disables, port 0 picks one).
    #[arg(long, global = true, value_name = "HOST:PORT")]
    pub metrics_addr: Option<String>,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long, global = true, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long, global = true, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh session mode: peer, client, router or in-process.
    #[arg(long = "bus-mode", global = true, value_name = "MODE")]
    pub bus_mode: Option<String>,
    /// Master seed.
    #[arg(long, global = true, value_name = "N")]
    pub seed: Option<u64>,
    /// Raw Zenoh setting (repeatable), e.g. --zenoh 'transport/link/tx/lease=5000'.
    #[arg(long, global = true, value_name = "KEY=JSON5")]
    pub zenoh: Vec<String>,
    /// Any configuration key (repeatable), e.g. --set replay.push-grasp.capacity=5000.
    #[arg(long = "set", global = true, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl CommonArgs {
    /// The configuration: file, then `--set`, then the dedicated flags.
    pub fn load_config(&self) -> anyhow::Result<Config> {
        let mut overrides = self.set.clone();
        if let Some(v) = &self.run_id {
            overrides.push(format!("run.id={}", toml_string(v)));
        }
        if let Some(v) = &self.run_dir {
            overrides.push(format!("run.dir={}", toml_string(&v.display().to_string())));
        }
        if let Some(v) = self.seed {
            overrides.push(format!("run.seed={v}"));
        }
        if let Some(v) = &self.metrics_addr {
            overrides.push(format!("metrics.addr={}", toml_string(v)));
        }
        if let Some(v) = &self.bus_mode {
            overrides.push(format!("bus.mode={}", toml_string(v)));
        }
        let list = |v: &[String]| {
            format!(
                "[{}]",
                v.iter()
                    .map(|s| toml_string(s))
                    .collect::<Vec<_>>()
                    .join(",")
            )
        };
        if !self.connect.is_empty() {
            overrides.push(format!("bus.connect={}", list(&self.connect)));
        }
        if !self.listen.is_empty() {
            overrides.push(format!("bus.listen={}", list(&self.listen)));
        }
        for z in &self.zenoh {
            let (k, v) = z
                .split_once('=')
                .ok_or_else(|| anyhow::anyhow!("--zenoh `{z}`: expected KEY=JSON5"))?;
            overrides.push(format!("bus.zenoh.{k}={}", toml_string(v)));
        }
        Ok(Config::load(self.config.as_deref(), &overrides)?)
    }
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Train in one process: replay, learner and actors on the in-process bus.
    Train(TrainArgs),
    /// Run the learner (push-grasp DQN) until Ctrl-C / SIGTERM; resumes from the run's
    /// newest checkpoint.
    Learner(LearnerArgs),
    /// Run one actor (physics rollouts) until Ctrl-C / SIGTERM.
    Actor(ActorArgs),
    /// Evaluate a policy by the reference test protocol (completion, grasp success,
    /// action efficiency, grasp-to-push ratio).
    Eval(EvalArgs),
    /// Learning curves (PNG) and report.md of a training run.
    Report(ReportArgs),
    /// Run the prioritized replay service (both task tables) until Ctrl-C / SIGTERM.
    Replay(ReplayArgs),
    /// Print the complete default configuration as documented TOML.
    Config(ConfigArgs),
    /// Run benchmarks; each prints {"bench", "value", "unit"} JSON lines with --json.
    Bench(BenchArgs),
    /// List the processes alive on the run's bus (liveliness tokens).
    Status(StatusArgs),
    /// Simulation tools: `sim snapshot` writes the camera images and heightmaps (or, with
    /// `--task pick-place`, both stereo views with detections and the policy image) as PNG.
    Sim(SimArgs),
    /// Pick-place perception: `detector train` trains the centre-point object detector
    /// on an `armada sim dataset` folder.
    Detector(DetectorArgs),
    /// Benchmark helper: the receiving end of `bench bus` (started by it).
    #[command(hide = true)]
    BenchSink(SinkArgs),
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Actor threads (default: train.actors).
    #[arg(long, value_name = "N")]
    pub actors: Option<usize>,
    /// Stop when the run holds this many actions (default: train.max_actions; 0 = until
    /// Ctrl-C).
    #[arg(long, value_name = "N")]
    pub max_actions: Option<u64>,
    /// Continue the run from its newest checkpoint, replay data and action log.
    #[arg(long)]
    pub resume: bool,
    /// Pick-place: who controls the stages (default: sim.pick-place.mode).
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Pick-place: scripted-expert demonstration episodes per actor first (default:
    /// train.demos).
    #[arg(long, value_name = "N")]
    pub demos: Option<u64>,
    /// Pick-place: stop when the run holds this many environment steps, earlier sessions
    /// included (default: train.max_env_steps).
    #[arg(long, value_name = "N")]
    pub max_steps: Option<u64>,
}

/// `--mode` of pick-place.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeArg {
    /// The policy approaches; a scripted controller grasps and lifts (seed 001).
    Hybrid,
    /// The policy controls the whole task.
    Pure,
}

#[derive(Args, Debug)]
pub struct LearnerArgs {}

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// The run folder (runs/<run-id>).
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// Window of the grasp success rate.
    #[arg(long, default_value_t = 200)]
    pub window: usize,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvalPolicy {
    /// The trained network of --checkpoint, ε = 0 (pick-place: the mean action).
    Learned,
    /// docs/reference.md §8's depth heuristics: the best grasp, else the best push (pick-place:
    /// the scripted expert for the whole task).
    Heuristic,
    /// Only the learned grasp map.
    GraspOnly,
    /// A random primitive at a random pixel and rotation (pick-place: uniform actions).
    Random,
    /// A random grasp among those `sim.push-grasp.action_mask` allows: what the mask
    /// alone is worth, without a network.
    MaskedGrasp,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Checkpoint folder (a run's `checkpoints/` or one checkpoint in it).
    #[arg(long, value_name = "DIR")]
    pub checkpoint: Option<PathBuf>,
    /// Random clutter of N reference blocks.
    #[arg(long, value_name = "N")]
    pub random: Option<usize>,
    /// Random clutter of N novel blocks (never trained on).
    #[arg(long, value_name = "N")]
    pub novel: Option<usize>,
    /// Test arrangements: reference preset `.txt` or Armada `.toml` files; with several,
    /// each is evaluated into its own subfolder and a table compares them.
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub scenario: Vec<PathBuf>,
    /// Test runs (docs/reference.md §11: 30).
    #[arg(long, default_value_t = 30)]
    pub runs: usize,
    /// Pick-place: evaluation episodes.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Pick-place: objects per episode, 1–5 (default: sim.pick-place.num_objects).
    #[arg(long, value_name = "K")]
    pub objects: Option<usize>,
    /// Pick-place: who controls the stages (default: sim.pick-place.mode).
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    #[arg(long, value_enum, default_value_t = EvalPolicy::Learned)]
    pub policy: EvalPolicy,
    /// A run also ends after this many actions.
    #[arg(long, default_value_t = 100)]
    pub max_actions: usize,
    /// Occupied heightmap cells below which the workspace counts as clear
    /// (docs/reference.md §10: 10 when testing).
    #[arg(long, default_value_t = 10)]
    pub clear_cells: usize,
    /// Report folder: report.md, metrics.json, steps.jsonl (pick-place: episodes.jsonl
    /// and seed 001's Fig. 10 panels).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Print the metrics as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Skip the pictures (push-grasp: a Q-map PNG per action of a learned policy;
    /// pick-place: the Fig. 10 panels).
    #[arg(long)]
    pub no_pictures: bool,
    /// Push-grasp: the reference's test-time training: one learner update on each
    /// executed action, the checkpoint's weights restored at the start of every run.
    #[arg(long)]
    pub adapt: bool,
    /// Push-grasp, learned policies: never repeat an action that changed nothing (nor one
    /// within CELLS heightmap cells of it) until the scene changes — a departure from the
    /// reference's test protocol (`actor::policy::FailedActions`).
    #[arg(long, value_name = "CELLS")]
    pub avoid_repeats: Option<usize>,
    /// Push-grasp: run preset arrangements exactly as written, every run the same
    /// (default: each run perturbed as `eval.push-grasp` says).
    #[arg(long)]
    pub no_perturb: bool,
    /// Push-grasp: the three test sets — random clutter (`--random`, default 10 blocks),
    /// every arrangement of `--scenario-dir` (or the `--scenario` files), novel objects
    /// (`--novel`, default 10) — for each of `--suite-policies`, into one table
    /// (`<out>/report.md`, `<out>/metrics.json`).
    #[arg(long)]
    pub suite: bool,
    /// Push-grasp `--suite`: the arrangement folder.
    #[arg(long, value_name = "DIR", default_value = "scenarios/push-grasp")]
    pub scenario_dir: PathBuf,
    /// Push-grasp `--suite`: the policies, comma-separated (default: learned and
    /// grasp-only with a checkpoint, and heuristic and masked-grasp).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "POLICY,…")]
    pub suite_policies: Vec<EvalPolicy>,
}

#[derive(Args, Debug)]
pub struct ActorArgs {
    /// Index of this actor: its seed derives from the run seed and this.
    #[arg(long, default_value_t = 0)]
    pub index: u64,
    /// Bus id (default: actor-<index>, prior-<index> with --prior).
    #[arg(long)]
    pub id: Option<String>,
    /// Stop after this many actions (pick-place: environment steps) in this session (0:
    /// until Ctrl-C).
    #[arg(long, default_value_t = 0)]
    pub max_actions: u64,
    /// Push-grasp: act with the priors alone, without the network (every action drawn
    /// inside the action mask, the depth heuristic after repeated no-change outcomes),
    /// paced by actor.push-grasp.prior_actions_per_update over train.prior_actors such
    /// actors.
    #[arg(long)]
    pub prior: bool,
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Folder of the replay's segment logs and snapshots (default: <run>/replay).
    #[arg(long, value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ConfigArgs {
    /// Print the effective configuration (after --config and flags) instead of the
    /// documented defaults.
    #[arg(long)]
    pub effective: bool,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum)]
    pub what: BenchWhat,
    /// Print one JSON object per measurement instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Scale the number of operations (1.0 = the documented sizes).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// `bench net`: which push-grasp network, compact or reference (default: both), or
    /// densenet121 for only the DenseNet-121 units of `deploy/peers/bench_vpg.py`.
    #[arg(long, value_name = "NAME")]
    pub net: Option<String>,
    /// `bench net`: run the DenseNet-121 units' dense blocks layer by layer through
    /// candle's ops instead of as one fused op each (same results; for comparing).
    #[arg(long)]
    pub unfused: bool,
    /// `bench fleet`: the fleet sizes, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 4, 16, 64, 256])]
    pub fleet_sizes: Vec<usize>,
    /// `bench fleet`: seconds of load per fleet size.
    #[arg(long, default_value_t = 10.0)]
    pub fleet_seconds: f64,
    /// `bench fleet`: transitions per second of each synthetic actor (default:
    /// push-grasp 5, pick-place 50).
    #[arg(long)]
    pub fleet_rate: Option<f64>,
}

#[derive(Args, Debug)]
pub struct SimArgs {
    #[command(subcommand)]
    pub command: SimCommand,
}

#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Build a scene and write camera colour/depth and colour/depth heightmaps as PNG.
    Snapshot(SnapshotArgs),
    /// Pick-place: auto-labelled renders of both stereo cameras for training an object
    /// detector (YOLO pose format: a box and the top-face centre per object).
    Dataset(DatasetArgs),
}

#[derive(Args, Debug)]
pub struct DetectorArgs {
    #[command(subcommand)]
    pub command: DetectorCommand,
}

#[derive(Subcommand, Debug)]
pub enum DetectorCommand {
    /// Train the detector from scratch on a dataset of `armada sim dataset`; writes
    /// detector.safetensors, training.json and a loss/mAP curve PNG to --out.
    Train(DetectorTrainArgs),
    /// Test stereo perception with the detector (and the colour blob detector beside
    /// it) on fresh scenes: mAP@0.5 per camera, objects matched across the cameras,
    /// 3-D error of the top-face centre, detector time per frame pair.
    Eval(DetectorEvalArgs),
}

#[derive(Args, Debug)]
pub struct DetectorEvalArgs {
    /// The weights (default: sim.pick-place.detector_weights).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Scenes per appearance (seeds from --seed, away from the dataset's).
    #[arg(long, default_value_t = 50)]
    pub scenes: usize,
    /// Objects per scene, 1–5.
    #[arg(long, default_value_t = 5)]
    pub objects: usize,
    /// Appearances to test, comma-separated.
    #[arg(long, value_parser = parse_appearance, value_delimiter = ',', default_value = "same-colour,textured", value_name = "LOOK,…")]
    pub appearance: Vec<ObjectAppearance>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct DetectorTrainArgs {
    /// The dataset folder (`armada sim dataset --out DIR`).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Output folder (created).
    #[arg(long, value_name = "DIR", default_value = "runs/detector")]
    pub out: PathBuf,
    /// Passes over the training images.
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Images per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Adam's learning rate (a tenth of it for the last quarter of the epochs).
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// Use at most this many training images (0: all).
    #[arg(long, default_value_t = 0)]
    pub max_images: usize,
}

#[derive(Args, Debug)]
pub struct DatasetArgs {
    /// Output folder (created; `images/`, `depth/`, `labels/`, `dataset.yaml`).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Images to write (both cameras of a scene: two images per scene).
    #[arg(long, default_value_t = 2000)]
    pub images: usize,
    /// How objects look (sim.pick-place.appearance for these scenes): distinct,
    /// same-colour, random, textured or mixed.
    #[arg(long, value_parser = parse_appearance, default_value = "mixed", value_name = "LOOK")]
    pub appearance: ObjectAppearance,
    /// Most objects per scene (each scene draws 1 to this many).
    #[arg(long, default_value_t = 5)]
    pub max_objects: usize,
    /// Most scripted-expert control steps before a scene's render (each scene draws
    /// 0 to this many), so that some objects are held, moved or hidden by the arm.
    #[arg(long, default_value_t = 40)]
    pub max_expert_steps: usize,
    /// Share of the scenes (the last ones) written to the validation split.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
}

/// `sim dataset --appearance`: the config's own names (serde), so the flag and
/// `--set sim.pick-place.appearance=…` accept the same words.
fn parse_appearance(s: &str) -> Result<ObjectAppearance, String> {
    use serde::Deserialize;
    use serde::de::IntoDeserializer;
    ObjectAppearance::deserialize(IntoDeserializer::<serde::de::value::Error>::into_deserializer(s))
        .map_err(|e| e.to_string())
}

#[derive(Args, Debug)]
pub struct SnapshotArgs {
    /// A scenario: a reference preset `.txt` file or an Armada `.toml` arrangement
    /// (default: random clutter of `sim.push-grasp.num_objects` blocks).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Use the novel (never trained on) shapes for random clutter.
    #[arg(long)]
    pub novel: bool,
    /// A training scene as the actors draw it (a structured group, alone or with drops
    /// around it, or a random drop); `--seed` draws another.
    #[arg(long, conflicts_with_all = ["scenario", "novel"])]
    pub training: bool,
    /// Output folder (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchWhat {
    /// Sum tree (in process) and the replay service fed from another process.
    Replay,
    /// Raw Zenoh between two processes.
    Bus,
    /// Simulation: camera render, heightmap and actions (push-grasp); steps/s without
    /// images, with the policy image and with stereo perception (`--task pick-place`).
    Sim,
    /// Networks: Q-map decisions, DQN update, DenseNet-121 forward and train step.
    Net,
    /// Pick-place SAC: update at batch 256 and 64, NatureCNN update, one action.
    Sac,
    /// A replay process and N synthetic actors (real-sized stored transitions at a set
    /// rate, no physics) with a learner-shaped load: inserts, ack and sample latency,
    /// priority updates, weights fan-out, replay RSS and CPU, per fleet size.
    Fleet,
    /// Generated inputs for every reader of outside bytes (wire decoders, reassembler,
    /// log, snapshot, checkpoint, scenario): inputs, panics (must be 0), peak RSS.
    Fuzz,
}

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// Seconds to wait for liveliness replies.
    #[arg(long, default_value_t = 2.0)]
    pub wait: f64,
}

#[derive(Args, Debug)]
pub struct SinkArgs {
    /// Key to count messages on.
    #[arg(long)]
    pub key: String,
}
