//! The evaluation rows' two layouts: rows stored before the packs (one deflated body a
//! column) and packed rows (request, response and original deflated as one stream) read
//! back alike through `GET /v1/evaluations/{id}`, `?original=true` and a session's pages,
//! on SQLite and on PostgreSQL; and what the service stores now is packed.

use crate::common;

use common::TestApp;
use serde_json::{Value, json};
use tdsteer::service::osi::OSI_PROTOBUF;
use tdsteer::service::store::Pool;
use tdsteer::service::store::evaluations::{
    NewEvaluation, Original, Received, compress, now_ms, packed_bodies,
};

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/osi/four_obstacles_two_edges"
);

/// One evaluation's bodies as received and sent.
struct Bodies {
    request: Vec<u8>,
    response: Vec<u8>,
    original: Option<(&'static str, Vec<u8>)>,
}

/// A row of `bodies` at `time`, in the layout before the packs or packed.
fn row(
    session: &str,
    time: f64,
    bodies: &Bodies,
    packed: bool,
    created_at_ms: i64,
) -> NewEvaluation {
    let (request, response, original) = if packed {
        packed_bodies(
            &bodies.request,
            &bodies.response,
            bodies
                .original
                .as_ref()
                .map(|(media_type, bytes)| Received { media_type, bytes }),
        )
    } else {
        (
            compress(&bodies.request),
            compress(&bodies.response),
            bodies
                .original
                .as_ref()
                .map(|(media_type, bytes)| Original {
                    media_type: (*media_type).to_owned(),
                    bytes: compress(bytes),
                }),
        )
    };
    NewEvaluation {
        id: uuid::Uuid::now_v7(),
        session: Some(session.to_owned()),
        time: Some(time),
        created_at_ms,
        model_version: "layout-test".to_owned(),
        request,
        response,
        original,
    }
}

/// The answers about `id`: the stored evaluation's text, and the body as received with its
/// content type.
async fn read_back(app: &TestApp, id: uuid::Uuid) -> (String, String, Vec<u8>) {
    let stored = app.get(&format!("/v1/evaluations/{id}")).await;
    assert_eq!(stored.status(), 200);
    let stored = stored.text().await.expect("a body");
    let original = app
        .get(&format!("/v1/evaluations/{id}?original=true"))
        .await;
    assert_eq!(original.status(), 200);
    let media_type = common::content_type(&original);
    let bytes = original.bytes().await.expect("a body").to_vec();
    (stored, media_type, bytes)
}

async fn both_layouts_read_back_alike(app: &TestApp) {
    let snapshot = std::fs::read(format!("{FIXTURE}.expected.json")).expect("the fixture");
    let osi = std::fs::read(format!("{FIXTURE}.osi.pb")).expect("the fixture");
    // Not serde's spacing: the bytes must come back as they went in.
    let response = b"{ \"steering_angle\": 0.0125, \"objects\": [ {\"id\": \"car\"} ] }".to_vec();
    let cases = [
        Bodies {
            request: snapshot.clone(),
            response: response.clone(),
            original: None,
        },
        Bodies {
            request: snapshot.clone(),
            response: response.clone(),
            original: Some((OSI_PROTOBUF, osi.clone())),
        },
        Bodies {
            request: snapshot.clone(),
            response: response.clone(),
            original: Some(("application/json", b"{\"time\": 1,\n \"ego\": {}}".to_vec())),
        },
    ];
    let session = "layouts";
    let created_at_ms = now_ms();
    let mut ids = Vec::new();
    for (i, bodies) in cases.iter().enumerate() {
        let old = row(session, 2.0 * i as f64, bodies, false, created_at_ms);
        let new = row(session, 2.0 * i as f64 + 1.0, bodies, true, created_at_ms);
        let (old_id, new_id) = (old.id, new.id);
        app.state.store.insert(old).await.expect("stored");
        app.state.store.insert(new).await.expect("stored");
        ids.extend([old_id, new_id]);

        let (old_text, old_type, old_bytes) = read_back(app, old_id).await;
        let (new_text, new_type, new_bytes) = read_back(app, new_id).await;
        // The request and response are embedded as stored, byte for byte (but for the
        // fixture's final newline, which JSON's embedding drops).
        for text in [&old_text, &new_text] {
            for body in [&bodies.request, &bodies.response] {
                let body = std::str::from_utf8(body).expect("UTF-8").trim_end();
                assert!(text.contains(body), "{text} lacks {body}");
            }
        }
        // The same answer but for the id and the time.
        let without = |text: &str| {
            let mut value: Value = serde_json::from_str(text).expect("JSON");
            let fields = value.as_object_mut().expect("an object");
            fields.remove("id");
            fields.remove("time");
            value
        };
        assert_eq!(without(&old_text), without(&new_text));
        let expected_type = bodies.original.as_ref().map(|(t, _)| *t);
        assert_eq!(
            without(&new_text)["original_media_type"],
            json!(expected_type)
        );
        let (want_type, want_bytes) = match &bodies.original {
            Some((media_type, bytes)) => (*media_type, bytes),
            None => ("application/json", &bodies.request),
        };
        assert_eq!((old_type.as_str(), &old_bytes), (want_type, want_bytes));
        assert_eq!((new_type.as_str(), &new_bytes), (want_type, want_bytes));
    }

    // The session's page holds both layouts in time order, with their bodies.
    let page: Value = app
        .get(&format!("/v1/sessions/{session}/evaluations?page_size=100"))
        .await
        .json()
        .await
        .expect("JSON");
    let listed = page["evaluations"].as_array().expect("a list");
    let listed_ids: Vec<String> = listed
        .iter()
        .map(|e| e["id"].as_str().expect("an id").to_owned())
        .collect();
    let want: Vec<String> = ids.iter().map(ToString::to_string).collect();
    assert_eq!(listed_ids, want);
    let request: Value = serde_json::from_slice(&snapshot).expect("JSON");
    let response: Value = serde_json::from_slice(&response).expect("JSON");
    for e in listed {
        assert_eq!(e["request"], request);
        assert_eq!(e["response"], response);
    }
}

#[tokio::test]
async fn rows_of_both_layouts_read_back_alike_on_sqlite() {
    let app = TestApp::spawn().await;
    both_layouts_read_back_alike(&app).await;
}

#[tokio::test]
async fn rows_of_both_layouts_read_back_alike_on_postgres() {
    let Some(app) = TestApp::builder().postgres(true).try_spawn().await else {
        return;
    };
    both_layouts_read_back_alike(&app).await;
}

/// What a POST and a stream store now: one pack a row, in `request` for a JSON body, in
/// `original` (beside its media type, the other two columns empty) for a stream's message.
#[tokio::test]
async fn the_service_stores_each_rows_bodies_as_one_pack() {
    use futures::{SinkExt, StreamExt};

    let app = TestApp::spawn().await;
    let posted = app.evaluate(&common::four_obstacles_two_edges()).await;
    assert_eq!(posted.status(), 200);
    let posted: Value = posted.json().await.expect("JSON");

    let url = format!("ws://{}/v1/sessions/packed/stream", app.addr);
    let (mut socket, _) = tokio_tungstenite::connect_async(url)
        .await
        .expect("the stream opens");
    let mut message = common::four_obstacles_two_edges();
    if let Some(fields) = message.as_object_mut() {
        fields.remove("session");
        fields.insert("time".to_owned(), json!(3.0));
    }
    socket
        .send(tokio_tungstenite::tungstenite::Message::text(
            message.to_string(),
        ))
        .await
        .expect("sent");
    let reply = socket.next().await.expect("a reply").expect("a message");
    let streamed: Value = serde_json::from_str(reply.to_text().expect("text")).expect("JSON");

    let Pool::Sqlite(pool) = app.state.store.pool() else {
        panic!("the default app stores in SQLite");
    };
    let layout = |id: &str| {
        let id = uuid::Uuid::parse_str(id).expect("a UUID");
        let pool = pool.clone();
        async move {
            let row: (Vec<u8>, Vec<u8>, Option<Vec<u8>>, Option<String>) = sqlx::query_as(
                "SELECT request, response, original, original_media_type \
                 FROM evaluations WHERE id = ?",
            )
            .bind(id.as_bytes().as_slice())
            .fetch_one(&pool)
            .await
            .expect("the row");
            row
        }
    };
    // 0xFE, then the format's version 1.
    let (request, response, original, media_type) =
        layout(posted["id"].as_str().expect("an id")).await;
    assert_eq!(request.get(..2), Some(&[0xFE, 1][..]));
    assert!(response.is_empty());
    assert_eq!((original, media_type), (None, None));

    let (request, response, original, media_type) =
        layout(streamed["id"].as_str().expect("an id")).await;
    assert!(request.is_empty() && response.is_empty());
    assert_eq!(
        original.as_ref().and_then(|o| o.get(..2)),
        Some(&[0xFE, 1][..])
    );
    assert_eq!(media_type.as_deref(), Some("application/json"));
    let sent = app
        .get(&format!(
            "/v1/evaluations/{}?original=true",
            streamed["id"].as_str().expect("an id")
        ))
        .await
        .text()
        .await
        .expect("a body");
    assert_eq!(sent, message.to_string());
}
