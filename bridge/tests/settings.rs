//! One rule for host settings: the bridge (C++ hosts, CARTA) and `cvol serve`'s library accept
//! and refuse the same `PluginConfig`/`Config` values, with the same message naming the
//! setting, because both go through `protocol::Config::validate`.

use carta_volume_bridge::{default_plugin_config, new_plugin, service_config, PluginConfig};

fn cases(root: &str) -> Vec<(&'static str, PluginConfig)> {
    let base = default_plugin_config(root);
    let with = |change: fn(&mut PluginConfig)| {
        let mut config = base.clone();
        change(&mut config);
        config
    };
    vec![
        ("defaults", base.clone()),
        ("brick_cache_bytes = 0", with(|c| c.brick_cache_bytes = 0)),
        ("gpu_texture_bytes = 0", with(|c| c.gpu_texture_bytes = 0)),
        ("open_cubes = 0", with(|c| c.open_cubes = 0)),
        ("max_inbound_bytes = 0", with(|c| c.max_inbound_bytes = 0)),
        ("max_bricks_per_request = 0", with(|c| c.max_bricks_per_request = 0)),
        ("max_requests_in_flight = 0", with(|c| c.max_requests_in_flight = 0)),
        ("send_window_bytes = 0", with(|c| c.send_window_bytes = 0)),
        ("max_list_entries = 0", with(|c| c.max_list_entries = 0)),
        ("worker_threads = 100000", with(|c| c.worker_threads = 100_000)),
        ("worker_threads = 3", with(|c| c.worker_threads = 3)),
        ("send_window_bytes = 1", with(|c| c.send_window_bytes = 1)),
        ("list_on_connect", with(|c| c.list_on_connect = true)),
        ("max_frame_samples = 0", with(|c| c.max_frame_samples = 0)),
        ("renderer = cpu", with(|c| c.renderer = "cpu".into())),
    ]
}

#[test]
fn both_hosts_accept_and_refuse_the_same_settings() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_str().unwrap();
    let mut refused = 0;
    for (name, plugin_config) in cases(root) {
        let bridge = new_plugin(&plugin_config).map(drop);
        let config = service_config(&plugin_config).expect("a known renderer");
        match (&bridge, config.validate()) {
            (Ok(()), Ok(())) => {}
            (Err(bridge_error), Err(rule)) => {
                refused += 1;
                assert!(bridge_error.contains(&rule.message), "{name}: {bridge_error} vs {rule}");
                // The Rust host refuses it before it listens, with the same sentence.
                let options = server::ServeOptions {
                    config,
                    host: std::net::Ipv4Addr::LOCALHOST.into(),
                    port: 0,
                    pages: None,
                    access: server::Access::new(std::net::Ipv4Addr::LOCALHOST.into(), None, &[]),
                };
                let served = server::serve(options, |_| panic!("{name}: the Rust host started"));
                let error = served.expect_err(name).to_string();
                assert_eq!(error, rule.message, "{name}");
            }
            (bridge, rule) => panic!("{name}: the bridge says {bridge:?}, the rule {rule:?}"),
        }
    }
    assert_eq!(refused, 10, "every zero and the thread count are refused");
}

/// A renderer the plugin does not know is refused with the setting named, before anything
/// starts.
#[test]
fn an_unknown_renderer_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = default_plugin_config(dir.path().to_str().unwrap());
    config.renderer = "vulkan".into();
    let error = new_plugin(&config).map(drop).unwrap_err();
    assert!(error.contains("setting renderer \"vulkan\""), "{error}");
}
