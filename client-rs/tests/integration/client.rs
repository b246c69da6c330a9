//! The client against real env-servers on 127.0.0.1:0 over real gRPC.

use uavdc_client::pb::session_request::Kind as Rq;
use uavdc_client::{Client, ConnectOptions, Connection, Error, RetryPolicy, Session, pb};

use crate::common::{self, rt, scenario};

/// A fixed action sequence: lane l at step t, flat.
fn actions(lanes: usize, t: usize) -> Vec<f32> {
    (0..lanes).flat_map(|l| common::action(l, t)).collect()
}

#[test]
fn unary_calls_and_the_pipelined_stream_give_the_same_bits() {
    let rt = rt();
    rt.block_on(async {
        let server = uavdc_server::start("127.0.0.1:0".parse().unwrap(), Default::default())
            .await
            .unwrap();
        let url = server.url();
        let opts = ConnectOptions::default();
        let client = Client::connect(&url, &opts).await.unwrap();
        let lanes = 3usize;
        let g = client
            .create_group(scenario(), 3, pb::AutoresetMode::AutoresetSameStep)
            .await
            .unwrap();
        assert_eq!(g.spec().protocol_version, uavdc_client::PROTOCOL_VERSION);
        assert!(g.estimated_bytes() > 0);
        let mut unary = vec![g.reset(&[4, 5, 6]).await.unwrap()];
        let mut rewards = Vec::new();
        let mut ended = 0;
        for t in 0..120 {
            let s = g.step(&actions(lanes, t)).await.unwrap();
            rewards.push(s.rewards.clone());
            ended += s.finished.len();
            unary.push(s.obs);
        }
        assert!(
            ended > 0,
            "no episode ended in 120 steps: the test steps too little"
        );
        g.close().await.unwrap();

        let conn = Connection::connect(&url, &opts).await.unwrap();
        let mut st = Session::open(&conn).await.unwrap();
        st.ping().await.unwrap();
        let sg = st
            .create_group(scenario(), 3, pb::AutoresetMode::AutoresetSameStep)
            .await
            .unwrap();
        let mut stream = vec![st.reset(&sg, &[4, 5, 6]).await.unwrap()];
        let mut stream_rewards = Vec::new();
        // Two steps in flight: the second is sent before the first's reply is read.
        st.step_send(&sg, &actions(lanes, 0)).await.unwrap();
        for t in 0..120 {
            if t + 1 < 120 {
                st.step_send(&sg, &actions(lanes, t + 1)).await.unwrap();
            }
            let s = st.step_recv(&sg).await.unwrap();
            stream_rewards.push(s.rewards);
            stream.push(s.obs);
        }
        let bits = |v: &Vec<Vec<f32>>| -> Vec<Vec<u32>> {
            v.iter()
                .map(|o| o.iter().map(|x| x.to_bits()).collect())
                .collect()
        };
        assert_eq!(bits(&unary), bits(&stream));
        assert_eq!(rewards, stream_rewards);

        // An in-band error names the field and leaves the stream usable.
        let e = st.step(&sg, &[0.0; 3]).await.unwrap_err();
        match &e {
            Error::Status(s) => {
                assert_eq!(s.code(), tonic::Code::InvalidArgument, "{e}");
                assert!(s.message().contains("actions"), "{e}");
            }
            other => panic!("{other}"),
        }
        st.step(&sg, &actions(lanes, 0)).await.unwrap();
        st.close(sg).await.unwrap();
        // A group of another stream is not this one's.
        assert!(matches!(
            st.call(Rq::Describe(pb::DescribeRequest { group_id: 9999 })).await,
            Err(Error::Status(s)) if s.code() == tonic::Code::NotFound
        ));
        server.shutdown().await.unwrap();
    });
}

#[test]
fn connection_errors_name_the_server_and_tokens_travel() {
    let rt = rt();
    let dir = std::env::temp_dir().join(format!("uavdc-client-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tokens = dir.join("tokens");
    std::fs::write(&tokens, "# ops\nsecret-one\n").unwrap();
    rt.block_on(async {
        let config = uavdc_server::ServerConfig {
            auth: Some(uavdc_server::auth::Tokens::load(&tokens).unwrap()),
            ..Default::default()
        };
        let server = uavdc_server::start("127.0.0.1:0".parse().unwrap(), config)
            .await
            .unwrap();
        let url = server.url();
        let anon = Client::connect(&url, &ConnectOptions::default())
            .await
            .unwrap();
        let e = anon
            .create_group(scenario(), 1, pb::AutoresetMode::AutoresetSameStep)
            .await
            .unwrap_err();
        assert!(
            matches!(&e, Error::Status(s) if s.code() == tonic::Code::Unauthenticated),
            "{e}"
        );
        let opts = ConnectOptions::default().with_token_file(&tokens).unwrap();
        let g = Client::connect(&url, &opts)
            .await
            .unwrap()
            .create_group(scenario(), 1, pb::AutoresetMode::AutoresetSameStep)
            .await
            .unwrap();
        g.reset(&[1]).await.unwrap();
        g.close().await.unwrap();
        // The stream carries the token too.
        let conn = Connection::connect(&url, &opts).await.unwrap();
        Session::open(&conn).await.unwrap().ping().await.unwrap();
        server.shutdown().await.unwrap();

        // Nothing listens there any more.
        let e = Client::connect(&url, &ConnectOptions::default())
            .await
            .unwrap_err()
            .to_string();
        assert!(e.contains(&url) && e.contains("cannot connect"), "{e}");
    });
    let empty = dir.join("empty");
    std::fs::write(&empty, "# nothing\n").unwrap();
    let e = ConnectOptions::default()
        .with_token_file(&empty)
        .unwrap_err()
        .to_string();
    assert!(e.contains("holds no token") && e.contains("empty"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Every lane's observations through a pool over `urls`; `kill` shuts server 0 down after
/// `at` steps.
async fn pool_run(
    urls: &[String],
    kill: Option<(uavdc_server::RunningServer, usize)>,
) -> Vec<Vec<u32>> {
    let retry = common::fast_retry(RetryPolicy::default().resolve_every);
    let (mut pool, obs) = common::pool(urls, retry).await;
    let mut out = vec![obs.iter().map(|x| x.to_bits()).collect()];
    let mut kill = kill;
    let all: Vec<usize> = (0..common::LANES).collect();
    for t in 0..80 {
        if let Some((_, at)) = &kill
            && *at == t
            && let Some((s, _)) = kill.take()
        {
            s.shutdown().await.expect("server 0 stops");
        }
        let a: Vec<[f32; 2]> = actions(common::LANES, t)
            .chunks_exact(2)
            .map(|c| [c[0], c[1]])
            .collect();
        let s = pool.step(&all, &a).await.expect("the pool steps");
        out.push(s.obs.iter().map(|x| x.to_bits()).collect());
    }
    pool.close().await;
    out
}

#[test]
fn a_pool_that_loses_a_server_goes_on_with_the_same_bits() {
    let rt = rt();
    rt.block_on(async {
        let start = || uavdc_server::start("127.0.0.1:0".parse().unwrap(), Default::default());
        let alone = start().await.unwrap();
        let reference = pool_run(&[alone.url()], None).await;
        alone.shutdown().await.unwrap();

        let (a, b) = (start().await.unwrap(), start().await.unwrap());
        let urls = [a.url(), b.url()];
        let survived = pool_run(&urls, Some((a, 30))).await;
        assert_eq!(survived, reference);
        b.shutdown().await.unwrap();
    });
}

/// A step naming a lane the pool does not have, or one lane twice, is refused before anything is
/// sent, and changes nothing: the next step gives the bits of a pool that never saw it.
#[test]
fn a_step_with_a_lane_out_of_range_or_given_twice_is_refused_and_changes_nothing() {
    let rt = rt();
    rt.block_on(async {
        let server = uavdc_server::start("127.0.0.1:0".parse().unwrap(), Default::default())
            .await
            .unwrap();
        let urls = [server.url()];
        let retry = common::fast_retry(RetryPolicy::default().resolve_every);
        let (mut clean, _) = common::pool(&urls, retry.clone()).await;
        let (mut pool, _) = common::pool(&urls, retry).await;
        let a = |n: usize| vec![[0.5_f32, 10.0]; n];
        let e = pool.step(&[0, 4], &a(2)).await.unwrap_err().to_string();
        assert_eq!(e, "lane 4 is not one of the pool's 4 lanes (0..4)");
        let e = pool.step(&[1, 2, 1], &a(3)).await.unwrap_err().to_string();
        assert_eq!(e, "lane 1 is given twice in one step");
        let all: Vec<usize> = (0..common::LANES).collect();
        let want = clean.step(&all, &a(common::LANES)).await.unwrap();
        let got = pool.step(&all, &a(common::LANES)).await.unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got.obs), bits(&want.obs));
        assert_eq!(got.rewards, want.rewards);
        clean.close().await;
        pool.close().await;
        server.shutdown().await.unwrap();
    });
}

#[test]
fn the_readme_agent_is_the_random_agent_example() {
    let readme = include_str!("../../../docs/RUST-CLIENT.md");
    let section = readme
        .split("# The Rust client")
        .nth(1)
        .expect("docs/RUST-CLIENT.md has its title");
    let code = section
        .split("```rust\n")
        .nth(1)
        .and_then(|s| s.split("```").next())
        .expect("a rust block");
    let example = include_str!("../../examples/random-agent.rs").replace("#[rustfmt::skip]\n", "");
    assert!(
        example.ends_with(code),
        "docs/RUST-CLIENT.md's Rust agent and examples/random-agent.rs differ"
    );
}
