// A Turtlebot3-like test robot on eProsima Fast DDS (Debian bookworm's
// libfastrtps 2.9), independent of delaytrack: a kinematic unicycle that
// publishes geometry_msgs/PoseStamped at 100 Hz (best effort, keep last 5,
// as vrpn_mocap does) and obeys geometry_msgs/Twist (reliable, keep last 10,
// as turtlebot3_node subscribes) after a fixed delay, on the DDS topics ROS 2
// maps them to ("rt" + the ROS name) under the types' ROS 2 DDS names
// (RosMsgs.idl).
//
// The robot: each received command (v m/s, omega rad/s) is queued and obeyed
// --delay s after its receipt, as the Waffle Pi's firmware takes it (clamped
// to 0.26 m/s and 1.82 rad/s, then truncated to 0.01, int32(x*100)/100; a
// value that is not finite stops the robot); a command older than 0.5 s is
// zero (the robot's watchdog). The unicycle is moved by its exact arc at
// 1 kHz on the steady clock; each pose is stamped with the wall-clock
// instant it holds.
//
// At exit (the duration reached, SIGINT or SIGTERM) it prints one line:
//   fastdds robot: N commands received (K not finite, Q queued at exit), final pose X Y THETA
// and, with --csv FILE, has written every published pose:
//   t,stamp,x,y,theta,v,omega (s since start, wall-clock s, m, m, rad, m/s, rad/s).
// Bad options: one line on stderr, exit status 2; a participant or an
// entity that cannot be created: one line, exit status 1.

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastrtps/xmlparser/XMLParser.h>
#include <fastrtps/xmlparser/XMLTree.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>

#include "gen/RosMsgs.h"
#include "gen/RosMsgsPubSubTypes.h"

using namespace eprosima::fastdds::dds;
namespace gm = geometry_msgs::msg::dds_;

namespace {

std::atomic<bool> g_stop{false};

void on_signal(int) { g_stop = true; }

const char* USAGE =
    "usage: fastdds_robot [--domain N] [--pose-topic TOPIC] [--cmd-topic TOPIC] [--delay S]\n"
    "                     [--duration S] [--initial-pose X,Y,THETA] [--profile FILE.xml]\n"
    "                     [--security-enclave DIR] [--csv FILE]\n"
    "  --domain N             DDS domain (default ROS_DOMAIN_ID, else 0)\n"
    "  --pose-topic TOPIC     ROS topic of the published PoseStamped (default /vrpn_mocap/turtlebot3/pose)\n"
    "  --cmd-topic TOPIC      ROS topic of the Twist obeyed (default /cmd_vel)\n"
    "  --delay S              delay from a command's receipt to its effect (default 0)\n"
    "  --duration S           run this long, then exit (default 30)\n"
    "  --initial-pose X,Y,TH  start pose, m, m, rad (default 0.7,0,pi/2)\n"
    "  --profile FILE.xml     Fast DDS XML profiles; its default participant profile applies\n"
    "                         (as FASTRTPS_DEFAULT_PROFILES_FILE does on a ROS 2 robot)\n"
    "  --security-enclave DIR DDS Security with an SROS2 enclave's files (cert.pem, key.pem,\n"
    "                         identity_ca.cert.pem, permissions_ca.cert.pem, governance.p7s,\n"
    "                         permissions.p7s), as rmw_fastrtps sets them\n"
    "  --csv FILE             write every published pose\n";

[[noreturn]] void bad(const std::string& what) {
    std::fprintf(stderr, "fastdds_robot: %s\n", what.c_str());
    std::exit(2);
}

double number(const std::string& option, const std::string& text) {
    char* end = nullptr;
    errno = 0;
    double v = std::strtod(text.c_str(), &end);
    if (text.empty() || end != text.c_str() + text.size() || errno != 0 || !std::isfinite(v)) {
        bad(option + " needs a finite number, not '" + text + "'");
    }
    return v;
}

struct Options {
    int domain = 0;
    std::string pose_topic = "/vrpn_mocap/turtlebot3/pose";
    std::string cmd_topic = "/cmd_vel";
    double delay = 0.0;
    double duration = 30.0;
    double x = 0.7, y = 0.0, theta = M_PI / 2;
    std::string profile, enclave, csv;
};

std::string dds_topic(const std::string& option, const std::string& ros) {
    if (ros.size() < 2 || ros[0] != '/' || ros.back() == '/' || ros.find("//") != std::string::npos) {
        bad(option + " needs an absolute ROS topic name such as /cmd_vel, not '" + ros + "'");
    }
    for (char c : ros) {
        if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '/')) {
            bad(option + ": '" + ros + "' is not a ROS topic name");
        }
    }
    return "rt" + ros;
}

bool readable(const std::string& path) {
    std::ifstream f(path);
    return f.good();
}

Options parse(int argc, char** argv) {
    Options o;
    if (const char* d = std::getenv("ROS_DOMAIN_ID"); d != nullptr && *d != '\0') {
        o.domain = static_cast<int>(number("ROS_DOMAIN_ID", d));
    }
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "-h" || a == "--help") {
            std::fputs(USAGE, stdout);
            std::exit(0);
        }
        if (i + 1 >= argc) {
            bad(a.rfind("--", 0) == 0 ? a + " needs a value" : "unknown argument '" + a + "'");
        }
        std::string v = argv[++i];
        if (a == "--domain") {
            double d = number(a, v);
            if (d != std::floor(d) || d < 0 || d > 232) bad("--domain must be a whole number in 0..232, not " + v);
            o.domain = static_cast<int>(d);
        } else if (a == "--pose-topic") {
            o.pose_topic = v;
        } else if (a == "--cmd-topic") {
            o.cmd_topic = v;
        } else if (a == "--delay") {
            o.delay = number(a, v);
            if (o.delay < 0 || o.delay > 10) bad("--delay must be in 0..10 s, not " + v);
        } else if (a == "--duration") {
            o.duration = number(a, v);
            if (o.duration <= 0 || o.duration > 86400) bad("--duration must be in (0, 86400] s, not " + v);
        } else if (a == "--initial-pose") {
            std::stringstream ss(v);
            std::string part;
            double p[3];
            int n = 0;
            while (std::getline(ss, part, ',')) {
                if (n == 3) bad("--initial-pose needs X,Y,THETA, not '" + v + "'");
                p[n++] = number(a, part);
            }
            if (n != 3) bad("--initial-pose needs X,Y,THETA, not '" + v + "'");
            o.x = p[0], o.y = p[1], o.theta = p[2];
        } else if (a == "--profile") {
            o.profile = v;
        } else if (a == "--security-enclave") {
            o.enclave = v;
        } else if (a == "--csv") {
            o.csv = v;
        } else {
            bad("unknown option '" + a + "'");
        }
    }
    dds_topic("--pose-topic", o.pose_topic);
    dds_topic("--cmd-topic", o.cmd_topic);
    if (!o.profile.empty()) {
        if (!readable(o.profile)) bad("--profile: cannot read " + o.profile);
        eprosima::fastrtps::xmlparser::up_base_node_t root;
        if (eprosima::fastrtps::xmlparser::XMLParser::loadXML(o.profile, root) !=
            eprosima::fastrtps::xmlparser::XMLP_ret::XML_OK) {
            bad("--profile: " + o.profile + " is not a Fast DDS XML profiles file");
        }
    }
    if (!o.enclave.empty()) {
        for (const char* f : {"cert.pem", "key.pem", "identity_ca.cert.pem", "permissions_ca.cert.pem", "governance.p7s",
                              "permissions.p7s"}) {
            if (!readable(o.enclave + "/" + f)) bad("--security-enclave: cannot read " + o.enclave + "/" + f);
        }
    }
    return o;
}

// The Waffle Pi's firmware: clamp, then int32(x*100)/100; false when not finite.
bool firmware(double v, double w, double& out_v, double& out_w) {
    if (!std::isfinite(v) || !std::isfinite(w)) return false;
    v = std::fmax(-0.26, std::fmin(0.26, v));
    w = std::fmax(-1.82, std::fmin(1.82, w));
    out_v = static_cast<int>(v * 100.0) / 100.0;
    out_w = static_cast<int>(w * 100.0) / 100.0;
    return true;
}

// The DDS Security properties rmw_fastrtps sets from an SROS2 enclave.
void secure(DomainParticipantQos& qos, const std::string& dir) {
    std::string file = "file://" + dir + "/";
    auto& p = qos.properties().properties();
    p.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
    p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", file + "identity_ca.cert.pem");
    p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate", file + "cert.pem");
    p.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key", file + "key.pem");
    p.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
    p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca", file + "permissions_ca.cert.pem");
    p.emplace_back("dds.sec.access.builtin.Access-Permissions.governance", file + "governance.p7s");
    p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions", file + "permissions.p7s");
    p.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
}

[[noreturn]] void fail(const std::string& what) {
    std::fprintf(stderr, "fastdds_robot: %s\n", what.c_str());
    std::exit(1);
}

struct Pending {
    double due;  // s since start
    double v, w;
    bool finite;
};

}  // namespace

int main(int argc, char** argv) {
    Options o = parse(argc, argv);
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);

    // The profiles file as a ROS 2 robot's environment names it: read by the
    // factory before its first participant, its default profile applied.
    if (!o.profile.empty()) setenv("FASTRTPS_DEFAULT_PROFILES_FILE", o.profile.c_str(), 1);
    auto* factory = DomainParticipantFactory::get_instance();
    factory->load_profiles();
    DomainParticipantQos pqos = factory->get_default_participant_qos();
    pqos.name("fastdds_robot");
    if (!o.enclave.empty()) secure(pqos, o.enclave);

    DomainParticipant* dp = factory->create_participant(o.domain, pqos);
    if (dp == nullptr) fail("no participant on domain " + std::to_string(o.domain) + " (see Fast DDS's log above)");
    TypeSupport pose_type(new gm::PoseStamped_PubSubType());
    TypeSupport twist_type(new gm::Twist_PubSubType());
    pose_type.register_type(dp);
    twist_type.register_type(dp);
    Topic* pose_topic = dp->create_topic(dds_topic("--pose-topic", o.pose_topic), pose_type.get_type_name(), TOPIC_QOS_DEFAULT);
    Topic* cmd_topic = dp->create_topic(dds_topic("--cmd-topic", o.cmd_topic), twist_type.get_type_name(), TOPIC_QOS_DEFAULT);
    Publisher* pub = dp->create_publisher(PUBLISHER_QOS_DEFAULT);
    Subscriber* sub = dp->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
    if (pose_topic == nullptr || cmd_topic == nullptr || pub == nullptr || sub == nullptr) fail("cannot create topics");

    DataWriterQos wqos = pub->get_default_datawriter_qos();
    wqos.reliability().kind = BEST_EFFORT_RELIABILITY_QOS;
    wqos.history().kind = KEEP_LAST_HISTORY_QOS;
    wqos.history().depth = 5;
    wqos.durability().kind = VOLATILE_DURABILITY_QOS;
    DataWriter* writer = pub->create_datawriter(pose_topic, wqos);
    DataReaderQos rqos = sub->get_default_datareader_qos();
    rqos.reliability().kind = RELIABLE_RELIABILITY_QOS;
    rqos.history().kind = KEEP_LAST_HISTORY_QOS;
    rqos.history().depth = 10;
    rqos.durability().kind = VOLATILE_DURABILITY_QOS;
    DataReader* reader = sub->create_datareader(cmd_topic, rqos);
    if (writer == nullptr || reader == nullptr) fail("cannot create the pose writer or the command reader (permissions?)");

    std::ofstream csv;
    if (!o.csv.empty()) {
        csv.open(o.csv);
        if (!csv) fail("cannot write " + o.csv);
        csv << "t,stamp,x,y,theta,v,omega\n";
        csv << std::fixed << std::setprecision(9);
    }

    const double dt = 0.001, timeout = 0.5;
    const int pose_every = 10;  // 100 Hz
    double x = o.x, y = o.y, th = o.theta;
    double v = 0.0, w = 0.0, command_time = -1e300;
    long received = 0, nonfinite = 0;
    std::deque<Pending> pending;
    auto start = std::chrono::steady_clock::now();
    double wall_start = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    gm::Twist_ twist;
    SampleInfo info;
    gm::PoseStamped_ msg;
    msg.header().frame_id("world");

    for (long k = 0; !g_stop; ++k) {
        double t = k * dt;
        if (t >= o.duration) break;
        double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        while (reader->take_next_sample(&twist, &info) == ReturnCode_t::RETCODE_OK) {
            if (!info.valid_data) continue;
            ++received;
            double cv = 0.0, cw = 0.0;
            bool finite = firmware(twist.linear().x(), twist.angular().z(), cv, cw);
            pending.push_back({now + o.delay, cv, cw, finite});
        }
        while (!pending.empty() && pending.front().due <= t) {
            const Pending& p = pending.front();
            v = p.finite ? p.v : 0.0;
            w = p.finite ? p.w : 0.0;
            nonfinite += p.finite ? 0 : 1;
            command_time = t;
            pending.pop_front();
        }
        double cv = t - command_time <= timeout ? v : 0.0;
        double cw = t - command_time <= timeout ? w : 0.0;
        if (std::fabs(cw) > 1e-12) {
            x += cv / cw * (std::sin(th + cw * dt) - std::sin(th));
            y -= cv / cw * (std::cos(th + cw * dt) - std::cos(th));
        } else {
            x += cv * dt * std::cos(th);
            y += cv * dt * std::sin(th);
        }
        th += cw * dt;
        if ((k + 1) % pose_every == 0) {
            double stamp = wall_start + (k + 1) * dt;
            double sec = std::floor(stamp);
            msg.header().stamp().sec(static_cast<int32_t>(sec));
            msg.header().stamp().nanosec(static_cast<uint32_t>(std::fmin((stamp - sec) * 1e9, 999999999.0)));
            msg.pose().position().x(x);
            msg.pose().position().y(y);
            msg.pose().position().z(0.0);
            msg.pose().orientation().x(0.0);
            msg.pose().orientation().y(0.0);
            msg.pose().orientation().z(std::sin(th / 2));
            msg.pose().orientation().w(std::cos(th / 2));
            writer->write(&msg);
            if (csv) csv << (k + 1) * dt << ',' << stamp << ',' << x << ',' << y << ',' << th << ',' << cv << ',' << cw << '\n';
        }
        std::this_thread::sleep_until(start + std::chrono::microseconds((k + 1) * 1000));
    }

    if (csv) csv.close();
    dp->delete_contained_entities();
    factory->delete_participant(dp);
    std::printf("fastdds robot: %ld commands received (%ld not finite, %zu queued at exit), final pose %.6f %.6f %.6f\n", received,
                nonfinite, pending.size(), x, y, th);
    return 0;
}
