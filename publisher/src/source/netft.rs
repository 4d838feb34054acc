//! A live six-axis force/torque sensor that speaks ATI's Net F/T RDT protocol (Raw Data
//! Transfer) over UDP, the de-facto protocol of F/T sensors on robot arms and feet.
//!
//! The publisher sends the 8-byte request (header 0x1234, command 2: start high-speed
//! streaming, sample count 0: without end) to the sensor's port 49152 once its readers are
//! ready, and command 0 to stop when it ends; the sensor answers with
//! one 36-byte big-endian record per reading: the RDT sequence number, the F/T sequence
//! number, a status word and the six counts Fx, Fy, Fz, Tx, Ty, Tz, which the sensor's counts
//! per force and torque unit turn into N and N·m. A jump of the RDT sequence number is that
//! many lost packets: the readings are numbered past them, so that the classifier counts them
//! as missing. A non-zero status word ends the run with the status named; a sensor that sends
//! nothing for the silence bound ends it cleanly, named too.
//!
//! No crate implements RDT (it is a few fixed-size records), so it is written here.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use common::dataset::{ChannelStats, Modality};
use common::messages::GroundTruth;

use super::{Reading, SampleSource, SourceError};

/// The port a Net F/T sensor listens on for RDT requests.
pub const RDT_PORT: u16 = 49152;
/// The request's header, and its command to start high-speed real-time streaming.
const RDT_HEADER: u16 = 0x1234;
const START_STREAMING: u16 = 2;
const STOP_STREAMING: u16 = 0;
/// An RDT record: three u32 and six i32, big-endian.
pub const RECORD_LEN: usize = 36;

/// How a sensor is reached and read.
#[derive(Debug, Clone, PartialEq)]
pub struct NetFtSettings {
    /// `HOST[:PORT]`; the port is [`RDT_PORT`] when absent.
    pub address: String,
    /// The sensor's counts per N and per N·m (its calibration, on its web page).
    pub counts_per_force: f64,
    pub counts_per_torque: f64,
    /// The rate the sensor is set to stream at, in Hz.
    pub rate_hz: f64,
    /// A sensor silent for this long has stopped.
    pub silence: Duration,
}

/// One RDT record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RdtRecord {
    pub rdt_sequence: u32,
    pub ft_sequence: u32,
    pub status: u32,
    pub counts: [i32; 6],
}

impl RdtRecord {
    /// Parses a datagram; `None` unless it is exactly one record.
    pub fn parse(datagram: &[u8]) -> Option<Self> {
        let bytes: &[u8; RECORD_LEN] = datagram.try_into().ok()?;
        let word = |i: usize| [bytes[4 * i], bytes[4 * i + 1], bytes[4 * i + 2], bytes[4 * i + 3]];
        Some(Self {
            rdt_sequence: u32::from_be_bytes(word(0)),
            ft_sequence: u32::from_be_bytes(word(1)),
            status: u32::from_be_bytes(word(2)),
            counts: std::array::from_fn(|c| i32::from_be_bytes(word(3 + c))),
        })
    }

    /// The record as a sensor sends it.
    pub fn to_bytes(&self) -> [u8; RECORD_LEN] {
        let mut bytes = [0u8; RECORD_LEN];
        let words = [self.rdt_sequence, self.ft_sequence, self.status]
            .into_iter()
            .chain(self.counts.iter().map(|&c| c as u32));
        for (chunk, word) in bytes.chunks_exact_mut(4).zip(words) {
            chunk.copy_from_slice(&word.to_be_bytes());
        }
        bytes
    }
}

/// The 8-byte RDT request.
pub fn rdt_request(command: u16, sample_count: u32) -> [u8; 8] {
    let mut request = [0u8; 8];
    request[..2].copy_from_slice(&RDT_HEADER.to_be_bytes());
    request[2..4].copy_from_slice(&command.to_be_bytes());
    request[4..].copy_from_slice(&sample_count.to_be_bytes());
    request
}

/// The sensor as one stream of six channels (Fx, Fy, Fz in N, Tx, Ty, Tz in N·m).
pub struct NetFtSensor {
    socket: UdpSocket,
    sensor: SocketAddr,
    settings: NetFtSettings,
    /// Whether the request to stream was sent.
    streaming: bool,
    /// The RDT sequence number expected next.
    next_rdt: Option<u32>,
    lost: u64,
    readings: u64,
    /// Why the stream ended early, once it has.
    failure: Option<String>,
}

/// How long one receive waits before the source looks for a stop request again.
const RECEIVE_SLICE: Duration = Duration::from_millis(100);

impl NetFtSensor {
    /// Binds a local UDP port, and asks the sensor to stream.
    pub fn connect(settings: &NetFtSettings) -> Result<Self, SourceError> {
        let failed = |what: &str, e: std::io::Error| {
            SourceError::Empty(format!("--netft {}: {what}: {e}", settings.address))
        };
        let with_port = if settings.address.contains(':') {
            settings.address.clone()
        } else {
            format!("{}:{RDT_PORT}", settings.address)
        };
        let sensor = with_port
            .to_socket_addrs()
            .map_err(|e| failed("not a HOST[:PORT]", e))?
            .next()
            .ok_or_else(|| SourceError::Empty(format!("--netft {}: no address", settings.address)))?;
        for (name, value) in [
            ("--netft-counts-per-force", settings.counts_per_force),
            ("--netft-counts-per-torque", settings.counts_per_torque),
            ("--netft-rate", settings.rate_hz),
        ] {
            common::error::check_positive(name, value)?;
        }
        let local: SocketAddr = if sensor.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let socket = UdpSocket::bind(local).map_err(|e| failed("cannot bind a UDP port", e))?;
        socket
            .set_read_timeout(Some(RECEIVE_SLICE))
            .map_err(|e| failed("cannot set the receive timeout", e))?;
        Ok(Self {
            socket,
            sensor,
            settings: settings.clone(),
            streaming: false,
            next_rdt: None,
            lost: 0,
            readings: 0,
            failure: None,
        })
    }

    /// Asks the sensor to stream, at the first tick: after the readers answered, so that no
    /// reading waits in the socket meanwhile.
    fn start_streaming(&mut self) -> bool {
        if let Err(e) = self.socket.send_to(&rdt_request(START_STREAMING, 0), self.sensor) {
            self.failure = Some(format!(
                "--netft {}: cannot send the RDT request: {e}",
                self.settings.address
            ));
            return false;
        }
        self.streaming = true;
        true
    }

    fn value(&self, channel: usize, count: i32) -> f32 {
        let per_unit = if channel < 3 {
            self.settings.counts_per_force
        } else {
            self.settings.counts_per_torque
        };
        (f64::from(count) / per_unit) as f32
    }

    /// The next record, `None` when the sensor fell silent or a stop was requested.
    fn receive(&mut self) -> Option<RdtRecord> {
        let mut datagram = [0u8; 64];
        let started = Instant::now();
        loop {
            if common::transport::termination_requested() {
                return None;
            }
            match self.socket.recv_from(&mut datagram) {
                // Another sender, or not one record: not the sensor's reading.
                Ok((len, from)) if from == self.sensor => {
                    if let Some(record) = RdtRecord::parse(&datagram[..len]) {
                        return Some(record);
                    }
                }
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.failure = Some(format!("--netft {}: receive failed: {e}", self.settings.address));
                    return None;
                }
            }
            if started.elapsed() >= self.settings.silence {
                if self.readings == 0 {
                    self.failure = Some(format!(
                        "the Net F/T sensor at {} did not answer the RDT request within {:.1} s",
                        self.sensor,
                        self.settings.silence.as_secs_f64()
                    ));
                    return None;
                }
                common::status!(
                    "publisher: the Net F/T sensor at {} sent nothing for {:.1} s after {} readings; the stream ends",
                    self.sensor,
                    self.settings.silence.as_secs_f64(),
                    self.readings
                );
                return None;
            }
        }
    }
}

impl Drop for NetFtSensor {
    fn drop(&mut self) {
        // Asks the sensor to stop streaming; a sensor gone already does not answer anyway.
        if self.streaming {
            let _ = self.socket.send_to(&rdt_request(STOP_STREAMING, 0), self.sensor);
        }
    }
}

impl SampleSource for NetFtSensor {
    fn describe(&self) -> String {
        format!(
            "the Net F/T sensor at {} ({} Hz, {} counts per N, {} counts per N m)",
            self.sensor,
            self.settings.rate_hz,
            self.settings.counts_per_force,
            self.settings.counts_per_torque
        )
    }

    fn stream_count(&self) -> usize {
        1
    }

    fn channel_count(&self) -> usize {
        6
    }

    fn sample_rate_hz(&self) -> f64 {
        self.settings.rate_hz
    }

    fn modalities(&self) -> Vec<Modality> {
        vec![Modality::new("force", 0..3), Modality::new("torque", 3..6)]
    }

    fn tick_count(&self) -> u64 {
        0
    }

    fn training_stats(&self) -> Result<ChannelStats, SourceError> {
        Err(SourceError::Empty(
            "--netft: a live sensor has no training statistics, the unit of --bias, --load and --noise"
                .into(),
        ))
    }

    fn is_live(&self) -> bool {
        true
    }

    fn next_tick(&mut self, readings: &mut [Reading]) -> bool {
        if !self.streaming && !self.start_streaming() {
            return false;
        }
        let Some(record) = self.receive() else {
            return false;
        };
        if record.status != 0 {
            self.failure = Some(format!(
                "the Net F/T sensor at {} reports status 0x{:08x} (RDT sequence {}) after {} readings",
                self.sensor, record.status, record.rdt_sequence, self.readings
            ));
            return false;
        }
        // Packets the network lost: the sequence numbers between the last one and this.
        self.lost = match self.next_rdt {
            Some(next) => u64::from(record.rdt_sequence.wrapping_sub(next)),
            None => 0,
        };
        self.next_rdt = Some(record.rdt_sequence.wrapping_add(1));
        self.readings += 1;
        let reading = &mut readings[0];
        for (c, &count) in record.counts.iter().enumerate() {
            reading.values[c] = self.value(c, count);
        }
        reading.truth = GroundTruth::UNKNOWN;
        reading.present = true;
        true
    }

    fn ticks_lost(&self) -> u64 {
        self.lost
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_big_endian_and_other_lengths_are_refused() {
        let record = RdtRecord {
            rdt_sequence: 7,
            ft_sequence: 0x0102_0304,
            status: 0,
            counts: [1_000_000, -2, 3, -4_000_000, 5, i32::MIN],
        };
        let bytes = record.to_bytes();
        assert_eq!(&bytes[..4], &[0, 0, 0, 7]);
        assert_eq!(&bytes[4..8], &[1, 2, 3, 4]);
        assert_eq!(&bytes[16..20], &(-2i32).to_be_bytes());
        assert_eq!(RdtRecord::parse(&bytes), Some(record));
        assert_eq!(RdtRecord::parse(&bytes[..35]), None);
        assert_eq!(RdtRecord::parse(&[0u8; 37]), None);
        assert_eq!(rdt_request(2, 0), [0x12, 0x34, 0, 2, 0, 0, 0, 0]);
    }
}
