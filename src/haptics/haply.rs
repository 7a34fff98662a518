//! Haply's Inverse3 (and, where present, the Verse Grip handle's orientation and
//! buttons) through the Haply Inverse Service's WebSocket API (JSON, by default
//! `ws://localhost:10001`, `--haply-url`).
//!
//! A small blocking client on `tungstenite` rather than the `haply` crate: that crate
//! runs on tokio with reqwest, env_logger and its own nalgebra (0.27, beside ours), a
//! runtime and a tree of dependencies for what is here one socket and two JSON shapes;
//! `tungstenite` is the WebSocket layer alone and `serde_json` is already a dependency.
//!
//! The socket lives on its own thread: it reads each state message the service sends
//! (`inverse3[0].state.cursor_position` and `cursor_velocity`, m and m/s in the
//! device's frame; `wireless_verse_grip[0].state.orientation`, a quaternion, and its
//! `buttons` `a`, `b`, `c` as bits 0, 1, 2) and answers each with the newest force
//! (`inverse3[0].commands.set_cursor_force.values`, N; the service streams state in
//! answer to commands). The servo loop never waits on the socket: `read` takes the
//! newest state and `write_force` leaves the newest force for the thread. A socket that
//! closes or fails, or no state for [`STALE_S`], makes `read` an error naming the device
//! and the URL; on every ending the thread sends a zero force while the link still
//! works. The Inverse3 has no torque output: it is never sent one.

use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use super::device::{DeviceSpecs, DeviceState, HapticDevice};
use crate::error::{Error, Result};

/// The Inverse Service's WebSocket address by default.
pub const DEFAULT_URL: &str = "ws://localhost:10001";
/// No new state for this long and the device counts as lost, s.
pub const STALE_S: f64 = 0.25;
/// How long `open` waits for the first state message, s.
pub const OPEN_TIMEOUT_S: f64 = 3.0;

/// The Inverse3's nominal figures as Haply publishes them (peak force, N; a box around
/// its workspace, m) and a renderable stiffness rheotouch assumes, N/m.
pub fn inverse3_specs() -> DeviceSpecs {
    DeviceSpecs {
        name: "Haply Inverse3".into(),
        max_force_n: 10.0,
        max_continuous_force_n: 3.3,
        max_stiffness_n_per_m: 3000.0,
        workspace_m: [[-0.2, -0.2, -0.12], [0.2, 0.2, 0.12]],
        max_torque_n_m: 0.0,
    }
}

/// What the socket thread shares with the servo loop.
#[derive(Debug, Default)]
struct Shared {
    /// The newest state and when it came.
    state: Mutex<Option<(Instant, DeviceState)>>,
    /// The newest force to send, N.
    force: Mutex<[f64; 3]>,
    /// Why the link ended, once it has.
    error: Mutex<Option<String>>,
    /// Set to end the thread (it sends a zero force first).
    stop: AtomicBool,
}

/// One state message's readings; `None` where the message has no Inverse3.
pub fn parse_state(v: &Value) -> Option<(String, DeviceState)> {
    let inv = v.get("inverse3")?.as_array()?.first()?;
    let id = inv.get("device_id")?.as_str()?.to_string();
    let state = inv.get("state")?;
    let vec3 = |o: Option<&Value>| -> Option<[f64; 3]> {
        let o = o?;
        Some([
            o.get("x")?.as_f64()?,
            o.get("y")?.as_f64()?,
            o.get("z")?.as_f64()?,
        ])
    };
    let position_m = vec3(state.get("cursor_position"))?;
    let velocity_m_s = vec3(state.get("cursor_velocity")).unwrap_or([0.0; 3]);
    let grip = v
        .get("wireless_verse_grip")
        .or_else(|| v.get("verse_grip"))
        .and_then(|g| g.as_array())
        .and_then(|g| g.first())
        .and_then(|g| g.get("state"));
    let orientation = grip.and_then(|g| g.get("orientation")).and_then(|o| {
        let q = [
            o.get("w")?.as_f64()?,
            o.get("x")?.as_f64()?,
            o.get("y")?.as_f64()?,
            o.get("z")?.as_f64()?,
        ];
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        (n.is_finite() && n > 0.5).then(|| q.map(|c| c / n))
    });
    let mut buttons = 0u32;
    if let Some(b) = grip.and_then(|g| g.get("buttons")) {
        for (bit, key) in ["a", "b", "c"].iter().enumerate() {
            if b.get(*key).and_then(|x| x.as_bool()) == Some(true) {
                buttons |= 1 << bit;
            }
        }
    }
    if !position_m
        .iter()
        .chain(&velocity_m_s)
        .all(|c| c.is_finite())
    {
        return None;
    }
    Some((
        id,
        DeviceState {
            time_s: 0.0,
            position_m,
            velocity_m_s,
            orientation,
            buttons,
        },
    ))
}

/// The command setting the Inverse3 `id`'s force, N.
pub fn force_command(id: &str, f: [f64; 3]) -> String {
    json!({
        "inverse3": [{
            "device_id": id,
            "commands": {"set_cursor_force": {"values": {"x": f[0], "y": f[1], "z": f[2]}}}
        }]
    })
    .to_string()
}

/// An Inverse3 through the Inverse Service.
pub struct HaplyDevice {
    url: String,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    start: Instant,
}

impl HaplyDevice {
    /// A device behind the Inverse Service at `url` (default [`DEFAULT_URL`], or
    /// `RHEOTOUCH_HAPLY_URL`).
    pub fn new(url: Option<String>) -> HaplyDevice {
        let url = url
            .or_else(|| std::env::var("RHEOTOUCH_HAPLY_URL").ok())
            .unwrap_or_else(|| DEFAULT_URL.into());
        HaplyDevice {
            url,
            shared: Arc::new(Shared::default()),
            thread: None,
            start: Instant::now(),
        }
    }

    fn lost(&self, why: &str) -> Error {
        Error::Device(format!("Haply Inverse3 at {}: {why}", self.url))
    }

    /// Ends the socket thread (it sends a zero force first) and waits for it.
    fn join(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Sends the force and marks the link ended on failure; `false` when it is.
fn send(
    ws: &mut WebSocket<MaybeTlsStream<TcpStream>>,
    id: &str,
    f: [f64; 3],
    shared: &Shared,
) -> bool {
    match ws.send(Message::text(force_command(id, f))) {
        Ok(()) => true,
        Err(e) => {
            if let Ok(mut slot) = shared.error.lock() {
                slot.get_or_insert(format!("the connection failed while sending a force: {e}"));
            }
            false
        }
    }
}

/// The socket thread (module docs).
fn socket_loop(mut ws: WebSocket<MaybeTlsStream<TcpStream>>, shared: Arc<Shared>, start: Instant) {
    let mut id: Option<String> = None;
    loop {
        if shared.stop.load(Ordering::Acquire) {
            if let Some(id) = &id {
                send(&mut ws, id, [0.0; 3], &shared);
            }
            let _ = ws.close(None);
            let _ = ws.flush();
            return;
        }
        let msg = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => {
                if let Ok(mut slot) = shared.error.lock() {
                    slot.get_or_insert(format!("the connection ended: {e}"));
                }
                return;
            }
        };
        let text = match &msg {
            Message::Text(t) => t.as_str().to_string(),
            Message::Binary(b) => String::from_utf8_lossy(b).into_owned(),
            Message::Close(_) => {
                if let Ok(mut slot) = shared.error.lock() {
                    slot.get_or_insert("the service closed the connection".into());
                }
                return;
            }
            _ => continue,
        };
        let Some((dev, mut state)) = serde_json::from_str::<Value>(&text)
            .ok()
            .as_ref()
            .and_then(parse_state)
        else {
            continue;
        };
        state.time_s = start.elapsed().as_secs_f64();
        if let Ok(mut s) = shared.state.lock() {
            *s = Some((Instant::now(), state));
        }
        let f = shared.force.lock().map(|f| *f).unwrap_or([0.0; 3]);
        let f = if shared.stop.load(Ordering::Acquire) {
            [0.0; 3]
        } else {
            f
        };
        if !send(&mut ws, &dev, f, &shared) {
            return;
        }
        id = Some(dev);
    }
}

impl HapticDevice for HaplyDevice {
    fn specs(&self) -> DeviceSpecs {
        inverse3_specs()
    }

    fn open(&mut self) -> Result<()> {
        self.join();
        self.shared = Arc::new(Shared::default());
        let (ws, _) = tungstenite::connect(self.url.as_str()).map_err(|e| {
            self.lost(&format!(
                "cannot connect ({e}); start the Haply Inverse Service, or give its address \
                 with --haply-url"
            ))
        })?;
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            // A read timeout lets the thread see `stop` while the service is quiet; no
            // Nagle delay on the force commands.
            let _ = s.set_read_timeout(Some(Duration::from_millis(20)));
            let _ = s.set_nodelay(true);
        }
        self.start = Instant::now();
        let (shared, start) = (self.shared.clone(), self.start);
        self.thread = Some(
            std::thread::Builder::new()
                .name("rheotouch haply socket".into())
                .spawn(move || socket_loop(ws, shared, start))
                .map_err(|e| Error::Device(format!("cannot start the Haply socket thread: {e}")))?,
        );
        // The first state (its device id) before the session starts.
        let deadline = Instant::now() + Duration::from_secs_f64(OPEN_TIMEOUT_S);
        loop {
            if self
                .shared
                .state
                .lock()
                .map(|s| s.is_some())
                .unwrap_or(false)
            {
                return Ok(());
            }
            if let Some(e) = self.shared.error.lock().ok().and_then(|e| e.clone()) {
                self.join();
                return Err(self.lost(&e));
            }
            if Instant::now() > deadline {
                self.join();
                return Err(self.lost(&format!(
                    "no Inverse3 state within {OPEN_TIMEOUT_S} s (is an Inverse3 connected to the \
                     service?)"
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn read(&mut self) -> Result<DeviceState> {
        if let Some(e) = self.shared.error.lock().ok().and_then(|e| e.clone()) {
            return Err(self.lost(&e));
        }
        let newest = self.shared.state.lock().ok().and_then(|s| *s);
        let Some((at, mut state)) = newest else {
            return Err(self.lost("no state yet"));
        };
        let age = at.elapsed().as_secs_f64();
        if age > STALE_S {
            return Err(self.lost(&format!(
                "no state for {:.0} ms (limit {:.0} ms): the device stopped answering",
                age * 1e3,
                STALE_S * 1e3
            )));
        }
        state.time_s = self.start.elapsed().as_secs_f64();
        Ok(state)
    }

    fn write_force(&mut self, force_n: [f64; 3]) -> Result<()> {
        if let Ok(mut f) = self.shared.force.lock() {
            *f = force_n;
        }
        match self.shared.error.lock().ok().and_then(|e| e.clone()) {
            Some(e) => Err(self.lost(&e)),
            None => Ok(()),
        }
    }

    fn close(&mut self) -> Result<()> {
        if let Ok(mut f) = self.shared.force.lock() {
            *f = [0.0; 3];
        }
        self.join();
        Ok(())
    }
}

impl Drop for HaplyDevice {
    fn drop(&mut self) {
        if let Ok(mut f) = self.shared.force.lock() {
            *f = [0.0; 3];
        }
        self.join();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_messages_and_force_commands_have_the_services_shape() {
        let msg = json!({
            "inverse3": [{"device_id": "04C3", "state": {
                "cursor_position": {"x": 0.1, "y": 0.02, "z": -0.05},
                "cursor_velocity": {"x": -0.001, "y": 0.0, "z": 0.002}}}],
            "wireless_verse_grip": [{"device_id": "1102", "state": {
                "orientation": {"w": 2.0, "x": 0.0, "y": 0.0, "z": 0.0},
                "buttons": {"a": true, "b": false, "c": true}}}]
        });
        let (id, s) = parse_state(&msg).unwrap();
        assert_eq!(id, "04C3");
        assert_eq!(s.position_m, [0.1, 0.02, -0.05]);
        assert_eq!(s.velocity_m_s, [-0.001, 0.0, 0.002]);
        assert_eq!(s.orientation, Some([1.0, 0.0, 0.0, 0.0]));
        assert_eq!(s.buttons, 0b101);
        // No handle: no orientation, no buttons.
        let bare = json!({"inverse3": [{"device_id": "1", "state": {
            "cursor_position": {"x": 0.0, "y": 0.0, "z": 0.0}}}]});
        let (_, s) = parse_state(&bare).unwrap();
        assert_eq!((s.orientation, s.buttons), (None, 0));
        assert!(parse_state(&json!({"inverse3": []})).is_none());
        let nan = json!({"inverse3": [{"device_id": "1", "state": {
            "cursor_position": {"x": "NaN", "y": 0.0, "z": 0.0}}}]});
        assert!(parse_state(&nan).is_none());
        let cmd: Value = serde_json::from_str(&force_command("04C3", [1.0, -2.0, 0.5])).unwrap();
        assert_eq!(cmd["inverse3"][0]["device_id"], "04C3");
        assert_eq!(
            cmd["inverse3"][0]["commands"]["set_cursor_force"]["values"]["y"],
            -2.0
        );
    }
}
