//! The serial link to an AYAB board: open, write framed messages, read and decode device
//! messages, and notice a disconnect (end of file, a read or write error, or the device path
//! vanishing) within `check_interval`.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialPortBuilderExt, SerialStream};

use super::error::DriverError;
use super::message::{DeviceMessage, DropCounts, HostMessage};
use super::protocol::BAUD_RATE;
use super::slip::{SlipDecoder, SlipStats};

/// The link is gone; `detail` says how it was noticed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkLost {
    pub detail: String,
}

/// An open serial link.
pub struct Link {
    port_path: PathBuf,
    port: SerialStream,
    slip: SlipDecoder,
    queue: VecDeque<DeviceMessage>,
    drops: DropCounts,
    check_interval: Duration,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("port", &self.port_path)
            .finish()
    }
}

/// Frames a host accepts: device messages are short, but allow for newer firmware's extras.
const HOST_MAX_ENCODED_FRAME: usize = 512;

impl Link {
    /// Opens `port` at 115200 8N1 and discards whatever was waiting in its input buffer.
    pub fn open(port: &str, check_interval: Duration) -> Result<Link, DriverError> {
        let open_err = |detail: String| DriverError::Open {
            port: port.to_string(),
            detail,
        };
        let stream = tokio_serial::new(port, BAUD_RATE)
            .data_bits(tokio_serial::DataBits::Eight)
            .parity(tokio_serial::Parity::None)
            .stop_bits(tokio_serial::StopBits::One)
            .flow_control(tokio_serial::FlowControl::None)
            .open_native_async()
            .map_err(|e| open_err(e.to_string()))?;
        stream
            .clear(tokio_serial::ClearBuffer::Input)
            .map_err(|e| open_err(e.to_string()))?;
        Ok(Link {
            port_path: PathBuf::from(port),
            port: stream,
            slip: SlipDecoder::new(HOST_MAX_ENCODED_FRAME),
            queue: VecDeque::new(),
            drops: DropCounts::default(),
            check_interval,
        })
    }

    pub async fn send(&mut self, msg: &HostMessage) -> Result<(), LinkLost> {
        self.send_raw(&msg.frame()).await
    }

    pub async fn send_raw(&mut self, frame: &[u8]) -> Result<(), LinkLost> {
        let write = async {
            self.port.write_all(frame).await?;
            self.port.flush().await
        };
        // A write that cannot finish in a second means the device is gone or wedged.
        match tokio::time::timeout(Duration::from_secs(1), write).await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(LinkLost {
                detail: format!("write failed: {e}"),
            }),
            Err(_) => Err(LinkLost {
                detail: "write did not complete within 1 s".to_string(),
            }),
        }
    }

    /// Messages already read and decoded but not yet returned by [`Link::recv`].
    pub fn queued(&self) -> impl Iterator<Item = &DeviceMessage> {
        self.queue.iter()
    }

    /// The next device message. Cancel-safe: bytes are consumed only by a completed read and
    /// decoded before the next await.
    pub async fn recv(&mut self) -> Result<DeviceMessage, LinkLost> {
        let mut buf = [0u8; 512];
        loop {
            if let Some(msg) = self.queue.pop_front() {
                return Ok(msg);
            }
            tokio::select! {
                read = self.port.read(&mut buf) => match read {
                    Ok(0) => return Err(LinkLost {
                        detail: "the port reached end of file (device unplugged?)".to_string(),
                    }),
                    Ok(n) => self.feed(&buf[..n]),
                    Err(e) => return Err(LinkLost { detail: format!("read failed: {e}") }),
                },
                _ = tokio::time::sleep(self.check_interval) => {
                    if !self.port_path.exists() {
                        return Err(LinkLost {
                            detail: format!("{} vanished", self.port_path.display()),
                        });
                    }
                }
            }
        }
    }

    fn feed(&mut self, bytes: &[u8]) {
        let (queue, drops) = (&mut self.queue, &mut self.drops);
        self.slip
            .push(bytes, |payload| match DeviceMessage::decode(payload) {
                Ok(msg) => queue.push_back(msg),
                Err(e) => {
                    tracing::debug!(error = %e, "dropped a device frame");
                    drops.count(&e);
                }
            });
    }

    /// Frames dropped so far: SLIP errors and undecodable messages.
    pub fn dropped(&self) -> (SlipStats, DropCounts) {
        (self.slip.stats(), self.drops)
    }
}
