//! Tests of the iceoryx2 transport: the conformance suite, plus what is particular to it.

#[cfg(test)]
mod conformance_tests {
    use super::super::*;

    crate::transport_conformance_tests!(
        Iceoryx2::builder("conformance")
            .default_plan(TopicPlan {
                depth: 20_000,
                subscribers: 6,
            })
            .build()
            .expect("iceoryx2 transport")
    );
}

#[cfg(test)]
mod particular {
    use super::super::*;
    use crate::message::Scalar;

    #[test]
    fn latest_follows_every_send_beside_a_deep_queue() {
        let key = crate::transport::conformance::unique_key("latest-deep");
        let mut plans = HashMap::new();
        plans.insert(
            key.clone(),
            TopicPlan {
                depth: 1024,
                subscribers: 6,
            },
        );
        let t = Iceoryx2::builder("latest-deep")
            .plans(plans)
            .build()
            .expect("transport");
        let mut tx = t.publisher::<Scalar>(&key).expect("publisher");
        let mut latest = t
            .subscriber::<Scalar>(&key, InputMode::Latest, None)
            .expect("latest");
        let mut queue = t
            .subscriber::<Scalar>(&key, InputMode::Queue(1024), None)
            .expect("queue");
        for n in 1..=3000u64 {
            let mut m = Scalar::default();
            m.header.seq = n;
            tx.send(&m).expect("send");
            if n % 5 == 0 {
                assert_eq!(
                    latest.try_recv().map(|m| m.header.seq),
                    Some(n),
                    "latest at {n}"
                );
            }
            if n % 500 == 0 {
                while queue.try_recv().is_some() {}
            }
        }
    }
}

#[cfg(test)]
mod blob_tests {
    use super::super::*;

    #[test]
    fn a_64_mib_blob_arrives_whole() {
        let key = crate::transport::conformance::unique_key("blob-64m");
        let t = Iceoryx2::builder("blob-64m")
            .default_plan(TopicPlan {
                depth: 2,
                subscribers: 2,
            })
            .build()
            .expect("transport");
        let mut tx = t.blob_publisher(&key).expect("publisher");
        let mut rx = t
            .blob_subscriber(&key, InputMode::Latest, None)
            .expect("subscriber");
        let data: Vec<u8> = (0..64usize << 20).map(|i| (i % 251) as u8).collect();
        tx.send(&Blob::new("weights/safetensors", data.clone()))
            .expect("send 64 MiB");
        let got = rx.try_recv().expect("the blob arrived");
        assert_eq!(&*got.format, "weights/safetensors");
        assert!(got.data[..] == data[..], "64 MiB arrived changed");
    }

    #[test]
    fn an_actor_holding_many_large_blobs_never_starves_the_publisher() {
        let key = crate::transport::conformance::unique_key("blob-hold");
        let t = Iceoryx2::builder("blob-hold")
            .default_plan(TopicPlan {
                depth: 16,
                subscribers: 2,
            })
            .build()
            .expect("transport");
        let mut tx = t.blob_publisher(&key).expect("publisher");
        let mut rx = t
            .blob_subscriber(&key, InputMode::Queue(16), None)
            .expect("subscriber");
        let mut held = Vec::new();
        for k in 0..(MAX_LENT as u8 + 6) {
            let data = vec![k; LEND_MIN_BYTES * 2];
            tx.send(&Blob::new("test/bytes", data)).expect("send");
            held.push(rx.try_recv().expect("arrived"));
        }
        for (k, b) in held.iter().enumerate() {
            assert!(b.data.iter().all(|&x| x == k as u8), "blob {k} changed");
        }
        drop(held);
        tx.send(&Blob::new("test/bytes", vec![9; LEND_MIN_BYTES]))
            .expect("send after release");
        assert_eq!(rx.try_recv().map(|b| b.data[0]), Some(9));
    }

    #[test]
    fn lent_blobs_released_on_other_threads_while_receiving() {
        // The subscriber's state is single-threaded (`ipc` flavour); lent samples are released
        // under its lock. Drop thousands of them on other threads while this one receives.
        let key = crate::transport::conformance::unique_key("blob-threads");
        let t = Iceoryx2::builder("blob-threads")
            .default_plan(TopicPlan {
                depth: 8,
                subscribers: 2,
            })
            .build()
            .expect("transport");
        let mut tx = t.blob_publisher(&key).expect("publisher");
        let mut rx = t
            .blob_subscriber(&key, InputMode::Queue(8), None)
            .expect("subscriber");
        let (give, take) = std::sync::mpsc::sync_channel::<Blob>(2);
        let droppers = std::thread::spawn(move || {
            let mut seen = 0u64;
            for blob in take {
                let k = blob.data[0];
                assert!(blob.data.iter().all(|&x| x == k), "a lent blob changed");
                let copy = blob.clone();
                std::thread::spawn(move || drop(copy));
                seen += 1;
            }
            seen
        });
        let mut got = 0u64;
        for n in 0..3000u32 {
            tx.send(&Blob::new(
                "test/bytes",
                vec![(n % 251) as u8; LEND_MIN_BYTES],
            ))
            .expect("send");
            while let Some(blob) = rx.try_recv() {
                got += 1;
                give.send(blob).expect("dropper alive");
            }
        }
        drop(give);
        assert_eq!(droppers.join().expect("no dropper panicked"), got);
        assert!(got > 2000, "only {got} of 3000 blobs arrived");
    }
}
