//! Two network namespaces joined by a veth pair, as two hosts: what the tests of the
//! loop across hosts (tests/zenoh.rs, tests/secure.rs) run their processes in. Root is
//! needed; every namespace and link made is removed on drop.

use std::process::Command;

use super::{bin_dir, command};

/// Two network namespaces joined by a veth pair: the supervisor (and plant) in one, the
/// controller in the other. Removed with everything in them on drop.
pub struct Hosts {
    /// The namespaces' names: the supervisor's, the controller's.
    pub ns: [String; 2],
    /// Their addresses on the veth pair.
    pub addr: [String; 2],
}

impl Hosts {
    pub fn new(tag: &str) -> Hosts {
        let id = std::process::id() % 10_000;
        let ns = [format!("cmm-{tag}-s{id}"), format!("cmm-{tag}-c{id}")];
        let hosts = Hosts { ns, addr: ["10.231.0.1".into(), "10.231.0.2".into()] };
        let (s, c) = (&hosts.ns[0], &hosts.ns[1]);
        for cmd in [
            format!("ip netns add {s}"),
            format!("ip netns add {c}"),
            format!("ip link add vs{id} netns {s} type veth peer name vc{id} netns {c}"),
            format!("ip -n {s} addr add 10.231.0.1/30 dev vs{id}"),
            format!("ip -n {c} addr add 10.231.0.2/30 dev vc{id}"),
            format!("ip -n {s} link set vs{id} up"),
            format!("ip -n {c} link set vc{id} up"),
            format!("ip -n {s} link set lo up"),
            format!("ip -n {c} link set lo up"),
        ] {
            sh(&cmd);
        }
        hosts
    }

    /// A workspace binary run inside namespace `i`.
    pub fn command(&self, i: usize, name: &str) -> Command {
        let _ = command(name); // checks it is built and fresh
        self.program(i, &bin_dir().join(name))
    }

    /// Any program run inside namespace `i`.
    pub fn program(&self, i: usize, program: &std::path::Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns[i]]).arg(program);
        c
    }

    /// Real packet loss: the kernel drops `per_mille` ‰ of what the controller sends to
    /// the plant (its controls, and its acknowledgements of states), at random (nftables
    /// in the controller's namespace; TCP retransmits what is lost).
    pub fn lose_to_plant(&self, per_mille: u32) {
        let ns = &self.ns[1];
        sh(&format!("ip netns exec {ns} nft add table inet cmmloss"));
        sh(&format!("ip netns exec {ns} nft add chain inet cmmloss out '{{ type filter hook output priority 0 ; }}'"));
        sh(&format!(
            "ip netns exec {ns} nft add rule inet cmmloss out ip daddr {} tcp dport 7448 numgen random mod 1000 '<' {per_mille} counter drop",
            self.addr[0]
        ));
    }

    /// Packets the loss rule dropped so far; the rule is removed.
    pub fn lost_to_plant(&self) -> u64 {
        let ns = &self.ns[1];
        let out =
            Command::new("ip").args(["netns", "exec", ns, "nft", "list", "table", "inet", "cmmloss"]).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        sh(&format!("ip netns exec {ns} nft delete table inet cmmloss"));
        let after = text.split("counter packets ").nth(1).expect("the loss rule's counter");
        after.split_whitespace().next().unwrap().parse().unwrap()
    }

    /// The controller's link goes down (or up again).
    pub fn controller_link(&self, up: bool) {
        let id = std::process::id() % 10_000;
        sh(&format!("ip -n {} link set vc{id} {}", self.ns[1], if up { "up" } else { "down" }));
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.ns {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

pub fn sh(cmd: &str) {
    let out = Command::new("sh").args(["-c", cmd]).output().unwrap();
    assert!(
        out.status.success(),
        "`{cmd}` failed (network namespaces need root): {}",
        String::from_utf8_lossy(&out.stderr)
    );
}
