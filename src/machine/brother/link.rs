//! The serial link to an AYAB board: open, pulse DTR to reset the board, write framed
//! messages, read and decode device messages (also without waiting: [`Link::drain`]), and
//! notice a disconnect (end of file, a read or write error, or the device path vanishing)
//! within `check_interval`.
//!
//! DTR is dropped the POSIX way, by setting the output speed to B0 (the USB-serial drivers of
//! Arduino boards — cdc_acm, ftdi_sio, ch341, cp210x — then drop the DTR line, and raise it
//! again when a speed is set), together with the modem-control ioctl where the port has one.
//! An Uno's auto-reset circuit resets the board on the edge. A pseudo-terminal has no modem
//! lines, but its master sees the speed, which is how the mock machine notices the pulse.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use futures::FutureExt;
use nix::sys::termios::{cfsetispeed, cfsetospeed, tcgetattr, tcsetattr, BaudRate, SetArg};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialPortBuilderExt, SerialStream};

use super::error::DriverError;
use super::message::{crc8, DeviceMessage, DropCounts, HostMessage};
use super::protocol::{id, BAUD_RATE};
use super::slip::{self, SlipDecoder, SlipStats};

/// The link is gone; `detail` says how it was noticed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkLost {
    pub detail: String,
}

/// An open serial link.
pub struct Link {
    port_path: PathBuf,
    port: SerialStream,
    /// A second descriptor of the same tty for the line settings (termios needs a safe file
    /// descriptor; the serial stream only lends a raw one). Opened before the serial port
    /// takes its exclusive lock, closed with the link.
    control: Option<std::fs::File>,
    slip: SlipDecoder,
    queue: VecDeque<DeviceMessage>,
    drops: DropCounts,
    check_interval: Duration,
    /// Reused buffers: a line is framed without allocating.
    payload_buf: Vec<u8>,
    frame_buf: Vec<u8>,
    /// reqInfo frames sent and cnfInfo answers taken (by [`Link::pop`] / [`Link::recv`]) since
    /// the input was last discarded: the firmware answers every reqInfo in order, so the
    /// k-th cnfInfo taken answers the k-th reqInfo or a later one (when an answer was lost).
    infos_sent: u64,
    infos_taken: u64,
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
        let control = {
            use std::os::unix::fs::OpenOptionsExt;
            std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .custom_flags(nix::libc::O_NOCTTY | nix::libc::O_NONBLOCK)
                .open(port)
                .ok()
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
            control,
            slip: SlipDecoder::new(HOST_MAX_ENCODED_FRAME),
            queue: VecDeque::with_capacity(1024),
            drops: DropCounts::default(),
            check_interval,
            payload_buf: Vec::with_capacity(64),
            frame_buf: Vec::with_capacity(128),
            infos_sent: 0,
            infos_taken: 0,
        })
    }

    /// Drops DTR for `pulse`, then raises it again: a board with an auto-reset circuit (an
    /// Arduino Uno) resets. Bytes read before are discarded.
    pub async fn pulse_dtr(&mut self, pulse: Duration) -> Result<(), DriverError> {
        let err = |detail: String| DriverError::Reset {
            port: self.port_path.display().to_string(),
            detail,
        };
        let control = self
            .control
            .as_ref()
            .ok_or_else(|| err("the port's line settings cannot be reached".to_string()))?;
        let mut t = tcgetattr(control).map_err(|e| err(format!("tcgetattr: {e}")))?;
        cfsetospeed(&mut t, BaudRate::B0).map_err(|e| err(format!("B0: {e}")))?;
        cfsetispeed(&mut t, BaudRate::B0).map_err(|e| err(format!("B0: {e}")))?;
        tcsetattr(control, SetArg::TCSANOW, &t).map_err(|e| err(format!("tcsetattr: {e}")))?;
        // Ports with modem-control lines also get the explicit ioctl (a pty has none).
        let _ = self.port.write_data_terminal_ready(false);
        tokio::time::sleep(pulse).await;
        self.port
            .set_baud_rate(BAUD_RATE)
            .map_err(|e| err(format!("restoring {BAUD_RATE} baud: {e}")))?;
        let _ = self.port.write_data_terminal_ready(true);
        self.discard_input();
        Ok(())
    }

    /// Forgets every byte and message received so far.
    pub fn discard_input(&mut self) {
        let _ = self.port.clear(tokio_serial::ClearBuffer::Input);
        self.queue.clear();
        self.slip = SlipDecoder::new(HOST_MAX_ENCODED_FRAME);
        self.infos_sent = 0;
        self.infos_taken = 0;
    }

    /// reqInfo frames sent since the input was last discarded.
    pub fn infos_sent(&self) -> u64 {
        self.infos_sent
    }

    /// cnfInfo answers taken since the input was last discarded. When this exceeds the
    /// [`Link::infos_sent`] read right before a reqInfo, the board has processed everything
    /// sent before that reqInfo (a lost answer only makes this later, never earlier).
    pub fn infos_taken(&self) -> u64 {
        self.infos_taken
    }

    fn take(&mut self, msg: Option<DeviceMessage>) -> Option<DeviceMessage> {
        if let Some(DeviceMessage::CnfInfo { .. }) = msg {
            self.infos_taken += 1;
        }
        msg
    }

    /// Sends cnfLine without allocating (the hot path); with `then_info`, a reqInfo follows in
    /// the same write, so the board takes both in one go.
    pub async fn send_line(
        &mut self,
        line: u8,
        flags: u8,
        data: &[u8],
        then_info: bool,
    ) -> Result<(), LinkLost> {
        self.payload_buf.clear();
        self.payload_buf
            .extend_from_slice(&[id::CNF_LINE, line, 0, flags]);
        self.payload_buf.extend_from_slice(data);
        let crc = crc8(&self.payload_buf);
        self.payload_buf.push(crc);
        self.frame_buf.clear();
        slip::encode_into(&self.payload_buf, &mut self.frame_buf);
        if then_info {
            slip::encode_into(&[id::REQ_INFO], &mut self.frame_buf);
            self.infos_sent += 1;
        }
        // The frame buffer is moved out for the write and back after, to keep it.
        let frame = std::mem::take(&mut self.frame_buf);
        let r = self.send_raw(&frame).await;
        self.frame_buf = frame;
        r
    }

    /// Reads and decodes whatever is readable now, without waiting; returns how many
    /// messages are queued.
    pub fn drain(&mut self) -> Result<usize, LinkLost> {
        let mut buf = [0u8; 512];
        loop {
            match self.port.read(&mut buf).now_or_never() {
                None => return Ok(self.queue.len()),
                Some(Ok(0)) => {
                    return Err(LinkLost {
                        detail: "the port reached end of file (device unplugged?)".to_string(),
                    })
                }
                Some(Ok(n)) => self.feed(&buf[..n]),
                Some(Err(e)) => {
                    return Err(LinkLost {
                        detail: format!("read failed: {e}"),
                    })
                }
            }
        }
    }

    /// Are decoded messages waiting?
    pub fn has_queued(&self) -> bool {
        !self.queue.is_empty()
    }

    /// The next message already decoded, without taking it.
    pub fn peek(&self) -> Option<&DeviceMessage> {
        self.queue.front()
    }

    /// The next message already decoded, if any.
    pub fn pop(&mut self) -> Option<DeviceMessage> {
        let msg = self.queue.pop_front();
        self.take(msg)
    }

    pub async fn send(&mut self, msg: &HostMessage) -> Result<(), LinkLost> {
        self.send_raw(&msg.frame()).await?;
        if *msg == HostMessage::ReqInfo {
            self.infos_sent += 1;
        }
        Ok(())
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
            if let Some(msg) = self.pop() {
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
