//! A small HTTP/1.1 client for the control API (`knitd ctl`, `knitd demo`, tests): one
//! connection per request over a plain TCP stream (the API is meant for loopback or a trusted
//! network with a token).

use std::net::SocketAddr;

use http_body_util::{BodyExt, Full};
use hyper::body::Bytes;
use hyper::Request;
use hyper_util::rt::TokioIo;
use serde::de::DeserializeOwned;
use serde::Serialize;
use tokio::net::TcpStream;

use super::api::ErrorBody;
use super::error::DaemonError;

/// Where the API is and how to authenticate.
#[derive(Debug, Clone)]
pub struct ApiClient {
    pub addr: SocketAddr,
    pub token: Option<String>,
}

/// The largest answer the client reads (a page of jobs with bounded texts is far smaller).
const MAX_RESPONSE_BYTES: usize = 64 << 20;

fn client_err(message: impl std::fmt::Display) -> DaemonError {
    DaemonError::Client {
        message: message.to_string(),
    }
}

/// A response body being streamed (for `/v1/events`).
pub struct Streaming {
    body: hyper::body::Incoming,
    _conn: tokio::task::JoinHandle<()>,
}

impl Streaming {
    /// The next chunk of bytes, `None` at the end.
    pub async fn next_chunk(&mut self) -> Result<Option<Bytes>, DaemonError> {
        loop {
            match self.body.frame().await {
                None => return Ok(None),
                Some(Err(e)) => return Err(client_err(e)),
                Some(Ok(frame)) => {
                    if let Ok(data) = frame.into_data() {
                        return Ok(Some(data));
                    }
                }
            }
        }
    }
}

impl ApiClient {
    pub fn new(addr: SocketAddr, token: Option<String>) -> ApiClient {
        ApiClient { addr, token }
    }

    async fn send(
        &self,
        method: &str,
        path: &str,
        body: Option<Vec<u8>>,
    ) -> Result<
        (
            hyper::StatusCode,
            hyper::body::Incoming,
            tokio::task::JoinHandle<()>,
        ),
        DaemonError,
    > {
        let stream = TcpStream::connect(self.addr)
            .await
            .map_err(|e| client_err(format!("cannot connect to {}: {e}", self.addr)))?;
        let (mut sender, conn) = hyper::client::conn::http1::handshake(TokioIo::new(stream))
            .await
            .map_err(client_err)?;
        let conn = tokio::spawn(async move {
            let _ = conn.await;
        });
        let mut req = Request::builder()
            .method(method)
            .uri(path)
            .header(hyper::header::HOST, self.addr.to_string());
        if let Some(token) = &self.token {
            req = req.header(hyper::header::AUTHORIZATION, format!("Bearer {token}"));
        }
        if body.is_some() {
            req = req.header(hyper::header::CONTENT_TYPE, "application/json");
        }
        let req = req
            .body(Full::new(Bytes::from(body.unwrap_or_default())))
            .map_err(client_err)?;
        let resp = sender.send_request(req).await.map_err(client_err)?;
        let status = resp.status();
        Ok((status, resp.into_body(), conn))
    }

    /// Sends a request and returns the raw JSON body of a 2xx answer.
    pub async fn request_raw(
        &self,
        method: &str,
        path: &str,
        body: Option<&impl Serialize>,
    ) -> Result<serde_json::Value, DaemonError> {
        let body = body
            .map(serde_json::to_vec)
            .transpose()
            .map_err(client_err)?;
        let (status, incoming, _conn) = self.send(method, path, body).await?;
        let bytes = http_body_util::Limited::new(incoming, MAX_RESPONSE_BYTES)
            .collect()
            .await
            .map_err(|e| client_err(format!("reading the answer: {e}")))?
            .to_bytes();
        if !status.is_success() {
            let (message, hint) = match serde_json::from_slice::<ErrorBody>(&bytes) {
                Ok(e) => (e.error, e.help.unwrap_or_default()),
                Err(_) => (String::from_utf8_lossy(&bytes).into_owned(), String::new()),
            };
            return Err(DaemonError::Api {
                status: status.as_u16(),
                message,
                hint,
            });
        }
        serde_json::from_slice(&bytes)
            .map_err(|e| client_err(format!("bad JSON from the API: {e}")))
    }

    /// Sends a request and decodes a 2xx answer.
    pub async fn request<T: DeserializeOwned>(
        &self,
        method: &str,
        path: &str,
        body: Option<&impl Serialize>,
    ) -> Result<T, DaemonError> {
        let value = self.request_raw(method, path, body).await?;
        serde_json::from_value(value)
            .map_err(|e| client_err(format!("unexpected JSON from the API: {e}")))
    }

    /// `GET` decoded.
    pub async fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T, DaemonError> {
        self.request("GET", path, None::<&()>).await
    }

    /// Opens a streaming `GET` (server-sent events).
    pub async fn stream(&self, path: &str) -> Result<Streaming, DaemonError> {
        let (status, body, conn) = self.send("GET", path, None).await?;
        if !status.is_success() {
            let bytes = body.collect().await.map_err(client_err)?.to_bytes();
            let message = serde_json::from_slice::<ErrorBody>(&bytes)
                .map(|e| e.error)
                .unwrap_or_else(|_| String::from_utf8_lossy(&bytes).into_owned());
            return Err(DaemonError::Api {
                status: status.as_u16(),
                message,
                hint: String::new(),
            });
        }
        Ok(Streaming { body, _conn: conn })
    }
}

/// Splits server-sent-event text into `(event name, data)` pairs; `buffer` keeps an incomplete
/// tail between chunks.
pub fn parse_sse(buffer: &mut String, chunk: &str) -> Vec<(String, String)> {
    buffer.push_str(chunk);
    let mut out = Vec::new();
    while let Some(end) = buffer.find("\n\n") {
        let block: String = buffer.drain(..end + 2).collect();
        let mut name = String::from("message");
        let mut data = Vec::new();
        for line in block.lines() {
            if let Some(v) = line.strip_prefix("event:") {
                name = v.trim_start().to_string();
            } else if let Some(v) = line.strip_prefix("data:") {
                data.push(v.strip_prefix(' ').unwrap_or(v).to_string());
            }
        }
        if !data.is_empty() {
            out.push((name, data.join("\n")));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sse_blocks_are_split_across_chunks_and_comments_skipped() {
        let mut buf = String::new();
        assert!(parse_sse(&mut buf, "event: job\ndata: {\"a\"").is_empty());
        let got = parse_sse(&mut buf, ":1}\n\n:keep-alive\n\nevent: knit\ndata: x\n\n");
        assert_eq!(
            got,
            vec![
                ("job".to_string(), "{\"a\":1}".to_string()),
                ("knit".to_string(), "x".to_string())
            ]
        );
        assert!(buf.is_empty());
    }
}
