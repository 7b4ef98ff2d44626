//! A simulated differential-drive robot on Dust DDS (a DDS vendor other
//! than Cyclone), speaking ROS 2's wire types: `geometry_msgs/PoseStamped`
//! out at `--rate` Hz (the motion capture's pose), `geometry_msgs/Twist` in
//! (the robot's `cmd_vel`), under ROS 2's DDS names (topic `rt/<name>`,
//! type `geometry_msgs::msg::dds_::PoseStamped_`).
//!
//! The robot is the paper's unicycle (1), stepped exactly at 1 kHz (an arc
//! per step), that obeys each command `--delay` s after it arrives: the
//! input delay `h` of (3). At exit it prints one line with the commands it
//! received and what its endpoints matched, and `--poses FILE` holds every
//! pose it published (`t,x,y,theta`: the stamp in s on the wall clock,
//! m, m, rad). SIGINT or SIGTERM ends it early, the line printed all the same.
//!
//! ```text
//! dustdds-robot [--domain N] [--pose-topic /vrpn_mocap/turtlebot3/pose]
//!               [--cmd-topic /cmd_vel] [--delay S] [--duration S] [--rate HZ]
//!               [--initial-pose X,Y,THETA] [--poses FILE]
//!               [--type-information on|off]
//! ```
//!
//! Bad options are one line on stderr and exit status 2.

use std::{
    collections::VecDeque,
    fs::File,
    io::{BufWriter, Write},
    process::ExitCode,
    sync::atomic::{AtomicBool, Ordering},
    time::{Instant, SystemTime, UNIX_EPOCH},
};

use dust_dds::{
    configuration::DustDdsConfigurationBuilder,
    domain::domain_participant_factory::DomainParticipantFactory,
    infrastructure::{
        listener::NO_LISTENER,
        qos::{DataReaderQos, DataWriterQos, QosKind},
        qos_policy::{HistoryQosPolicy, HistoryQosPolicyKind, ReliabilityQosPolicy, ReliabilityQosPolicyKind},
        sample_info::{ANY_INSTANCE_STATE, ANY_SAMPLE_STATE, ANY_VIEW_STATE},
        status::NO_STATUS,
        time::{Duration, DurationKind},
        type_support::DdsType,
    },
};

// ROS 2's messages as rosidl generates them for DDS (`<pkg>::msg::dds_::<Name>_`),
// field by field in the order of their .msg files.

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "builtin_interfaces::msg::dds_::Time_")]
struct Time {
    sec: i32,
    nanosec: u32,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "std_msgs::msg::dds_::Header_")]
struct Header {
    stamp: Time,
    frame_id: String,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "geometry_msgs::msg::dds_::Point_")]
struct Point {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "geometry_msgs::msg::dds_::Quaternion_")]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "geometry_msgs::msg::dds_::Pose_")]
struct Pose {
    position: Point,
    orientation: Quaternion,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "geometry_msgs::msg::dds_::PoseStamped_")]
struct PoseStamped {
    header: Header,
    pose: Pose,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "geometry_msgs::msg::dds_::Vector3_")]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(DdsType, Debug, Clone, Default)]
#[dust_dds(name = "geometry_msgs::msg::dds_::Twist_")]
struct Twist {
    linear: Vector3,
    angular: Vector3,
}

const POSE_TYPE: &str = "geometry_msgs::msg::dds_::PoseStamped_";
const TWIST_TYPE: &str = "geometry_msgs::msg::dds_::Twist_";

struct Options {
    domain: i32,
    pose_topic: String,
    cmd_topic: String,
    delay: f64,
    duration: f64,
    rate: f64,
    initial_pose: [f64; 3],
    poses: Option<String>,
    type_information: bool,
}

fn number(flag: &str, value: &str) -> Result<f64, String> {
    match value.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(format!("{flag} must be a finite number, not {value:?}")),
    }
}

/// ROS 2 topic name `/a/b` (a leading `/` implied) → DDS topic `rt/a/b`.
fn dds_topic(flag: &str, name: &str) -> Result<String, String> {
    let name = name.strip_prefix('/').unwrap_or(name);
    let ok = !name.is_empty()
        && !name.ends_with('/')
        && !name.contains("//")
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        && !name.starts_with(|c: char| c.is_ascii_digit());
    if ok {
        Ok(format!("rt/{name}"))
    } else {
        Err(format!("{flag} must be a ROS 2 topic name such as /cmd_vel, not {name:?}"))
    }
}

fn parse(args: &[String]) -> Result<Options, String> {
    let domain_env = std::env::var("ROS_DOMAIN_ID").unwrap_or_default();
    let mut o = Options {
        domain: 0,
        pose_topic: "rt/vrpn_mocap/turtlebot3/pose".into(),
        cmd_topic: "rt/cmd_vel".into(),
        delay: 0.0,
        duration: 10.0,
        rate: 100.0,
        initial_pose: [0.7, 0.0, std::f64::consts::FRAC_PI_2],
        poses: None,
        type_information: true,
    };
    let mut domain = if domain_env.trim().is_empty() { "0".to_string() } else { domain_env.trim().to_string() };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--domain" => domain = value()?,
            "--pose-topic" => o.pose_topic = dds_topic(flag, &value()?)?,
            "--cmd-topic" => o.cmd_topic = dds_topic(flag, &value()?)?,
            "--delay" => o.delay = number(flag, &value()?)?,
            "--duration" => o.duration = number(flag, &value()?)?,
            "--rate" => o.rate = number(flag, &value()?)?,
            "--poses" => o.poses = Some(value()?),
            "--initial-pose" => {
                let v = value()?;
                let parts: Vec<&str> = v.split(',').collect();
                if parts.len() != 3 {
                    return Err(format!("--initial-pose must be X,Y,THETA (m, m, rad), not {v:?}"));
                }
                for (i, p) in parts.iter().enumerate() {
                    o.initial_pose[i] = number("--initial-pose", p.trim())?;
                }
            }
            "--type-information" => {
                o.type_information = match value()?.as_str() {
                    "on" => true,
                    "off" => false,
                    v => return Err(format!("--type-information must be on or off, not {v:?}")),
                }
            }
            _ => return Err(format!("unknown option {flag:?}")),
        }
    }
    o.domain = match domain.parse::<i32>() {
        Ok(d) if (0..=232).contains(&d) => d,
        _ => return Err(format!("the domain must be 0..232, not {domain:?}")),
    };
    if o.delay < 0.0 || o.delay > 10.0 {
        return Err(format!("--delay must be 0..10 s, not {}", o.delay));
    }
    if o.duration <= 0.0 || o.duration > 3600.0 {
        return Err(format!("--duration must be in (0, 3600] s, not {}", o.duration));
    }
    if o.rate <= 0.0 || o.rate > 1000.0 {
        return Err(format!("--rate must be in (0, 1000] Hz, not {}", o.rate));
    }
    Ok(o)
}

/// Set by SIGINT or SIGTERM: the robot stops at its next step and prints its line.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// One exact step of the unicycle (1) at constant (v, ω) for dt s: an arc.
fn step(pose: &mut [f64; 3], v: f64, w: f64, dt: f64) {
    let [x, y, th] = *pose;
    if w.abs() > 1e-12 {
        pose[0] = x + v / w * ((th + w * dt).sin() - th.sin());
        pose[1] = y - v / w * ((th + w * dt).cos() - th.cos());
    } else {
        pose[0] = x + v * dt * th.cos();
        pose[1] = y + v * dt * th.sin();
    }
    pose[2] = th + w * dt;
}

/// A Dust DDS error as one line naming what failed.
fn dds(what: &'static str) -> impl Fn(dust_dds::infrastructure::error::DdsError) -> String {
    move |e| format!("{what}: {e:?}")
}

fn run(o: &Options) -> Result<String, String> {
    let factory = DomainParticipantFactory::get_instance();
    *factory.get_mut_configuration() = DustDdsConfigurationBuilder::new()
        .participant_announcement_interval(std::time::Duration::from_millis(500))
        .enable_type_information(o.type_information)
        .build()
        .map_err(dds("configuration"))?;
    let participant = factory.create_participant(o.domain, QosKind::Default, NO_LISTENER, NO_STATUS).map_err(dds("participant"))?;
    let pose_topic = participant
        .create_topic::<PoseStamped>(&o.pose_topic, POSE_TYPE, QosKind::Default, NO_LISTENER, NO_STATUS)
        .map_err(dds("pose topic"))?;
    let cmd_topic = participant
        .create_topic::<Twist>(&o.cmd_topic, TWIST_TYPE, QosKind::Default, NO_LISTENER, NO_STATUS)
        .map_err(dds("command topic"))?;
    let publisher = participant.create_publisher(QosKind::Default, NO_LISTENER, NO_STATUS).map_err(dds("publisher"))?;
    let subscriber = participant.create_subscriber(QosKind::Default, NO_LISTENER, NO_STATUS).map_err(dds("subscriber"))?;
    // As a motion capture publishes (best effort, keep last 5) and as
    // turtlebot3_node subscribes cmd_vel (reliable, keep last 10).
    let writer_qos = DataWriterQos {
        reliability: ReliabilityQosPolicy {
            kind: ReliabilityQosPolicyKind::BestEffort,
            max_blocking_time: DurationKind::Finite(Duration::new(0, 100_000_000)),
        },
        history: HistoryQosPolicy { kind: HistoryQosPolicyKind::KeepLast(5) },
        ..Default::default()
    };
    let reader_qos = DataReaderQos {
        reliability: ReliabilityQosPolicy {
            kind: ReliabilityQosPolicyKind::Reliable,
            max_blocking_time: DurationKind::Finite(Duration::new(0, 100_000_000)),
        },
        history: HistoryQosPolicy { kind: HistoryQosPolicyKind::KeepLast(10) },
        ..Default::default()
    };
    let writer =
        publisher.create_datawriter(&pose_topic, QosKind::Specific(writer_qos), NO_LISTENER, NO_STATUS).map_err(dds("pose writer"))?;
    let reader = subscriber
        .create_datareader::<Twist>(&cmd_topic, QosKind::Specific(reader_qos), NO_LISTENER, NO_STATUS)
        .map_err(dds("command reader"))?;
    let mut out = match &o.poses {
        Some(path) => {
            let mut f = BufWriter::new(File::create(path).map_err(|e| format!("--poses {path}: {e}"))?);
            writeln!(f, "t,x,y,theta").map_err(|e| format!("--poses {path}: {e}"))?;
            Some(f)
        }
        None => None,
    };

    let dt = 0.001;
    let pose_every = ((1.0 / (o.rate * dt)).round() as u64).max(1);
    let steps = (o.duration / dt).round() as u64;
    let start = Instant::now();
    let wall_start = SystemTime::now().duration_since(UNIX_EPOCH).map_err(|e| e.to_string())?.as_secs_f64();
    let mut pose = o.initial_pose;
    // (delivery time on the step clock in s, v, ω), in arrival order.
    let mut pending: VecDeque<(f64, f64, f64)> = VecDeque::new();
    let (mut v, mut w) = (0.0, 0.0);
    let (mut received, mut nonfinite, mut published) = (0u64, 0u64, 0u64);
    let mut last = (0.0, 0.0);
    let (mut writer_matched, mut reader_matched) = (0i32, 0i32);
    for k in 0..steps {
        if STOP.load(Ordering::SeqCst) {
            break;
        }
        let t = k as f64 * dt;
        if k % 2 == 0 {
            if let Ok(samples) = reader.take(32, ANY_SAMPLE_STATE, ANY_VIEW_STATE, ANY_INSTANCE_STATE) {
                let now = start.elapsed().as_secs_f64();
                for s in samples {
                    if let Some(c) = s.data {
                        received += 1;
                        pending.push_back((now + o.delay, c.linear.x, c.angular.z));
                    }
                }
            }
        }
        while let Some(&(due, cv, cw)) = pending.front() {
            if due > t {
                break;
            }
            pending.pop_front();
            if cv.is_finite() && cw.is_finite() {
                (v, w) = (cv, cw);
                last = (cv, cw);
            } else {
                nonfinite += 1;
                (v, w) = (0.0, 0.0);
            }
        }
        step(&mut pose, v, w, dt);
        if (k + 1) % pose_every == 0 {
            let stamp = wall_start + (k + 1) as f64 * dt;
            let sec = stamp.floor();
            let half = pose[2] / 2.0;
            let msg = PoseStamped {
                header: Header {
                    stamp: Time { sec: sec as i32, nanosec: ((stamp - sec) * 1e9).min(999_999_999.0) as u32 },
                    frame_id: "world".into(),
                },
                pose: Pose {
                    position: Point { x: pose[0], y: pose[1], z: 0.0 },
                    orientation: Quaternion { x: 0.0, y: 0.0, z: half.sin(), w: half.cos() },
                },
            };
            if writer.write(msg, None).is_ok() {
                published += 1;
                if let Some(f) = out.as_mut() {
                    writeln!(f, "{stamp:.6},{:.9},{:.9},{:.9}", pose[0], pose[1], pose[2]).map_err(|e| e.to_string())?;
                }
            }
        }
        if k % 1000 == 0 {
            if let Ok(s) = writer.get_publication_matched_status() {
                writer_matched = writer_matched.max(s.current_count);
            }
            if let Ok(s) = reader.get_subscription_matched_status() {
                reader_matched = reader_matched.max(s.current_count);
            }
        }
        let late = start.elapsed().as_secs_f64() - (t + dt);
        if late < 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(-late));
        }
    }
    if let Some(mut f) = out {
        f.flush().map_err(|e| e.to_string())?;
    }
    Ok(format!(
        "dustdds-robot: {received} commands received ({nonfinite} not finite), last v = {:.4} m/s, omega = {:.4} rad/s; \
         {published} poses published; pose writer matched {writer_matched} readers, command reader matched {reader_matched} writers",
        last.0, last.1
    ))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let options = match parse(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("dustdds-robot: {e}");
            return ExitCode::from(2);
        }
    };
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
    match run(&options) {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("dustdds-robot: {e}");
            ExitCode::from(1)
        }
    }
}
