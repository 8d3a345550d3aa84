//! LZF decompression (liblzf's format, used by PCD `binary_compressed`), bounds-checked.

/// Decompress `input` into exactly `out_len` bytes; `Err` says why the stream is bad.
pub(super) fn decompress(input: &[u8], out_len: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(out_len);
    let mut i = 0usize;
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            // A literal run of ctrl + 1 bytes.
            let n = ctrl + 1;
            if i + n > input.len() {
                return Err(format!("literal run at byte {} passes the end", i - 1));
            }
            if out.len() + n > out_len {
                return Err(format!("output exceeds the stated {out_len} bytes"));
            }
            out.extend_from_slice(&input[i..i + n]);
            i += n;
        } else {
            // A back reference: length (ctrl >> 5) + 2, extended by a byte when 7.
            let mut len = ctrl >> 5;
            if len == 7 {
                let Some(&e) = input.get(i) else {
                    return Err("back reference length passes the end".into());
                };
                len += e as usize;
                i += 1;
            }
            len += 2;
            let Some(&lo) = input.get(i) else {
                return Err("back reference offset passes the end".into());
            };
            i += 1;
            let back = ((ctrl & 0x1f) << 8) + lo as usize + 1;
            if back > out.len() {
                return Err(format!(
                    "back reference {back} bytes behind byte {} of the output",
                    out.len()
                ));
            }
            if out.len() + len > out_len {
                return Err(format!("output exceeds the stated {out_len} bytes"));
            }
            let start = out.len() - back;
            // Byte by byte: a reference may overlap the bytes it produces.
            for k in 0..len {
                let v = out[start + k];
                out.push(v);
            }
        }
    }
    if out.len() != out_len {
        return Err(format!(
            "stream gives {} bytes, the header says {out_len}",
            out.len()
        ));
    }
    Ok(out)
}

/// Compress as literal runs only (valid LZF, for tests and writers that need no ratio).
#[cfg(test)]
pub(super) fn literal_only(data: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(data.len() + data.len() / 32 + 1);
    for c in data.chunks(32) {
        v.push((c.len() - 1) as u8);
        v.extend_from_slice(c);
    }
    v
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn literals_and_back_references() {
        // "abc" literal, then a reference 3 back of length 7 (ctrl 5<<5 | 0, offset 2):
        // overlapping copy → "abcabcabca".
        let s = [2u8, b'a', b'b', b'c', 5 << 5, 2];
        assert_eq!(decompress(&s, 10).unwrap(), b"abcabcabca");
        // Long reference: len field 7 + extension 3 → 12 bytes.
        let s = [0u8, b'x', 7 << 5, 3, 0];
        assert_eq!(decompress(&s, 13).unwrap(), vec![b'x'; 13]);
        let data: Vec<u8> = (0..100u8).collect();
        assert_eq!(decompress(&literal_only(&data), 100).unwrap(), data);
    }

    #[test]
    fn bad_streams_are_refused() {
        assert!(decompress(&[5, 1, 2], 6).is_err());
        assert!(decompress(&[0, b'a', 1 << 5, 9], 4).is_err());
        assert!(decompress(&[2, b'a', b'b', b'c'], 4).is_err());
        assert!(decompress(&[2, b'a', b'b', b'c'], 2).is_err());
    }
}
