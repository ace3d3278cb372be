//! The byte layout of PX4's ULog (version 1), as PX4's
//! `docs/en/dev_log/ulog_file_format.md` and pyulog define it. Pure: every
//! function appends one message to a buffer.
//!
//! ```text
//! header       'U' 'L' 'o' 'g' 0x01 0x12 0x35 | version u8 | timestamp u64 (µs)
//! message      msg_size u16 (payload bytes) | msg_type u8 | payload
//! 'B' flags    compat_flags[8] | incompat_flags[8] | appended_offsets u64[3]
//! 'F' format   "name:type field;type[n] field;…"
//! 'I' info     key_len u8 | "type key" | value
//! 'P' param    key_len u8 | "int32_t|float key" | value
//! 'Q' default  default_types u8 | key_len u8 | "type key" | value
//! 'A' add sub  multi_id u8 | msg_id u16 | message name
//! 'D' data     msg_id u16 | the format's fields, packed, little-endian
//! 'L' string   log_level u8 ('0' EMERG … '7' DEBUG) | timestamp u64 | text
//! 'S' sync     2F 73 13 20 25 0C BB 12
//! 'O' dropout  duration u16 (ms)
//! ```
//! All integers are little-endian; a data message's first field is
//! `uint64_t timestamp`.

/// The file's first seven bytes, and the version this writer writes.
pub const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
pub const VERSION: u8 = 1;
/// A sync message's payload (a reader resynchronises on it after corruption).
pub const SYNC_MAGIC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];
/// `compat_flags[0]` bit 0: the log has default-parameter ('Q') messages.
pub const COMPAT_DEFAULT_PARAMETERS: u8 = 1;
/// `default_types` bits of a 'Q' message: the system-wide default, the
/// default of the current configuration.
pub const DEFAULT_SYSTEM: u8 = 1;
pub const DEFAULT_CONFIGURATION: u8 = 2;

/// Why a message cannot be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FormatError {
    #[error("ULog message of {0} bytes: longer than 65535")]
    TooLong(usize),
    #[error("ULog key `{0}` longer than 255 bytes")]
    KeyTooLong(String),
}

/// A field's type, with PX4's names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ty {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
    Bool,
    Char,
}

impl Ty {
    pub fn name(self) -> &'static str {
        match self {
            Ty::U8 => "uint8_t",
            Ty::I8 => "int8_t",
            Ty::U16 => "uint16_t",
            Ty::I16 => "int16_t",
            Ty::U32 => "uint32_t",
            Ty::I32 => "int32_t",
            Ty::U64 => "uint64_t",
            Ty::I64 => "int64_t",
            Ty::F32 => "float",
            Ty::F64 => "double",
            Ty::Bool => "bool",
            Ty::Char => "char",
        }
    }

    pub fn size(self) -> usize {
        match self {
            Ty::U8 | Ty::I8 | Ty::Bool | Ty::Char => 1,
            Ty::U16 | Ty::I16 => 2,
            Ty::U32 | Ty::I32 | Ty::F32 => 4,
            Ty::U64 | Ty::I64 | Ty::F64 => 8,
        }
    }
}

/// One field of a format: type, array length (1 for a scalar), name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub ty: Ty,
    pub len: usize,
    pub name: &'static str,
}

/// A scalar field.
pub const fn f(ty: Ty, name: &'static str) -> Field {
    Field { ty, len: 1, name }
}

/// An array field `type[len] name`.
pub const fn arr(ty: Ty, len: usize, name: &'static str) -> Field {
    Field { ty, len, name }
}

/// The 16-byte file header.
pub fn header(out: &mut Vec<u8>, timestamp: u64) {
    out.extend_from_slice(&MAGIC);
    out.push(VERSION);
    out.extend_from_slice(&timestamp.to_le_bytes());
}

/// Append a message of type `kind` whose payload `body` writes.
fn message(out: &mut Vec<u8>, kind: u8, body: impl FnOnce(&mut Vec<u8>)) -> Result<(), FormatError> {
    let start = out.len();
    out.extend_from_slice(&[0, 0, kind]);
    body(out);
    let n = out.len() - start - 3;
    if n > u16::MAX as usize {
        out.truncate(start);
        return Err(FormatError::TooLong(n));
    }
    out[start..start + 2].copy_from_slice(&(n as u16).to_le_bytes());
    Ok(())
}

/// 'B': the flag bits (must follow the header).
pub fn flag_bits(out: &mut Vec<u8>, compat: [u8; 8], incompat: [u8; 8]) {
    let _ = message(out, b'B', |o| {
        o.extend_from_slice(&compat);
        o.extend_from_slice(&incompat);
        o.extend_from_slice(&[0u8; 24]);
    });
}

/// The format string `name:type field;…` of a message.
pub fn format_string(name: &str, fields: &[Field]) -> String {
    let mut s = format!("{name}:");
    for fl in fields {
        if fl.len == 1 {
            s.push_str(&format!("{} {};", fl.ty.name(), fl.name));
        } else {
            s.push_str(&format!("{}[{}] {};", fl.ty.name(), fl.len, fl.name));
        }
    }
    s
}

/// The payload size of a format's data message (after `msg_id`).
pub fn size_of(fields: &[Field]) -> usize {
    fields.iter().map(|fl| fl.ty.size() * fl.len).sum()
}

/// 'F': a format definition.
pub fn format(out: &mut Vec<u8>, name: &str, fields: &[Field]) -> Result<(), FormatError> {
    let s = format_string(name, fields);
    message(out, b'F', |o| o.extend_from_slice(s.as_bytes()))
}

/// A key with its type, `type key`, checked for length.
fn key_bytes(o: &mut Vec<u8>, typed_key: &str) {
    o.push(typed_key.len() as u8);
    o.extend_from_slice(typed_key.as_bytes());
}

fn check_key(k: &str) -> Result<(), FormatError> {
    if k.len() > 255 {
        return Err(FormatError::KeyTooLong(k.to_string()));
    }
    Ok(())
}

/// 'I': a text information field (`char[len] key`).
pub fn info_str(out: &mut Vec<u8>, key: &str, value: &str) -> Result<(), FormatError> {
    let k = format!("char[{}] {key}", value.len());
    check_key(&k)?;
    message(out, b'I', |o| {
        key_bytes(o, &k);
        o.extend_from_slice(value.as_bytes());
    })
}

/// 'I': an `int32_t` information field.
pub fn info_i32(out: &mut Vec<u8>, key: &str, value: i32) -> Result<(), FormatError> {
    let k = format!("int32_t {key}");
    check_key(&k)?;
    message(out, b'I', |o| {
        key_bytes(o, &k);
        o.extend_from_slice(&value.to_le_bytes());
    })
}

/// 'I': a `uint32_t` information field.
pub fn info_u32(out: &mut Vec<u8>, key: &str, value: u32) -> Result<(), FormatError> {
    let k = format!("uint32_t {key}");
    check_key(&k)?;
    message(out, b'I', |o| {
        key_bytes(o, &k);
        o.extend_from_slice(&value.to_le_bytes());
    })
}

/// A parameter's value: PX4's parameters are `int32_t` or `float`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    Int32(i32),
    Float(f32),
}

impl ParamValue {
    fn typed_key(self, name: &str) -> String {
        match self {
            ParamValue::Int32(_) => format!("int32_t {name}"),
            ParamValue::Float(_) => format!("float {name}"),
        }
    }
    fn bytes(self) -> [u8; 4] {
        match self {
            ParamValue::Int32(v) => v.to_le_bytes(),
            ParamValue::Float(v) => v.to_le_bytes(),
        }
    }
}

/// 'P': a parameter (in the definitions: its value at the start; in the
/// data section: a change).
pub fn param(out: &mut Vec<u8>, name: &str, value: ParamValue) -> Result<(), FormatError> {
    let k = value.typed_key(name);
    check_key(&k)?;
    message(out, b'P', |o| {
        key_bytes(o, &k);
        o.extend_from_slice(&value.bytes());
    })
}

/// 'Q': a parameter's default (`default_types`: [`DEFAULT_SYSTEM`] | [`DEFAULT_CONFIGURATION`]).
pub fn param_default(out: &mut Vec<u8>, default_types: u8, name: &str, value: ParamValue) -> Result<(), FormatError> {
    let k = value.typed_key(name);
    check_key(&k)?;
    message(out, b'Q', |o| {
        o.push(default_types);
        key_bytes(o, &k);
        o.extend_from_slice(&value.bytes());
    })
}

/// 'A': subscribe `msg_id` to the format `name` (instance `multi_id`).
pub fn add_subscription(out: &mut Vec<u8>, multi_id: u8, msg_id: u16, name: &str) -> Result<(), FormatError> {
    message(out, b'A', |o| {
        o.push(multi_id);
        o.extend_from_slice(&msg_id.to_le_bytes());
        o.extend_from_slice(name.as_bytes());
    })
}

/// 'D': one sample of subscription `msg_id` (its fields, packed).
pub fn data(out: &mut Vec<u8>, msg_id: u16, payload: &[u8]) -> Result<(), FormatError> {
    message(out, b'D', |o| {
        o.extend_from_slice(&msg_id.to_le_bytes());
        o.extend_from_slice(payload);
    })
}

/// 'L': a logged string at syslog `level` 0 (emergency) … 7 (debug),
/// written as PX4 does, as the characters '0' … '7'. A text too long for
/// one message is cut.
pub fn logged_string(out: &mut Vec<u8>, level: u8, timestamp: u64, text: &str) {
    let max = u16::MAX as usize - 9;
    let mut end = text.len().min(max);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let _ = message(out, b'L', |o| {
        o.push(b'0' + level.min(7));
        o.extend_from_slice(&timestamp.to_le_bytes());
        o.extend_from_slice(&text.as_bytes()[..end]);
    });
}

/// 'S': a sync message.
pub fn sync(out: &mut Vec<u8>) {
    let _ = message(out, b'S', |o| o.extend_from_slice(&SYNC_MAGIC));
}

/// 'O': samples lost for `duration_ms` (saturated at 65535 ms).
pub fn dropout(out: &mut Vec<u8>, duration_ms: u64) {
    let d = duration_ms.min(u16::MAX as u64) as u16;
    let _ = message(out, b'O', |o| o.extend_from_slice(&d.to_le_bytes()));
}

/// A data payload built field by field in a format's order; each value's
/// type is checked against the format (a mismatch is a bug in the topic's
/// encoder: the unit tests run every encoder).
pub struct Payload<'a> {
    fields: &'a [Field],
    field: usize,
    elem: usize,
    pub bytes: Vec<u8>,
}

impl<'a> Payload<'a> {
    pub fn new(fields: &'a [Field], mut bytes: Vec<u8>) -> Self {
        bytes.clear();
        Self { fields, field: 0, elem: 0, bytes }
    }

    fn next(&mut self, ty: Ty) {
        let fl = self.fields.get(self.field);
        assert!(fl.is_some_and(|fl| fl.ty == ty), "field {} is {:?}, not {ty:?}", self.field, fl);
        self.elem += 1;
        if self.elem == fl.map_or(1, |fl| fl.len) {
            self.field += 1;
            self.elem = 0;
        }
    }

    /// Every field written.
    pub fn complete(&self) -> bool {
        self.field == self.fields.len()
    }

    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.next(Ty::U64);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.next(Ty::U32);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.next(Ty::U16);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.next(Ty::U8);
        self.bytes.push(v);
        self
    }
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.next(Ty::Bool);
        self.bytes.push(v as u8);
        self
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.next(Ty::F32);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.next(Ty::F64);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32s(&mut self, v: &[f32]) -> &mut Self {
        for &x in v {
            self.f32(x);
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bytes as the spec lays them out, written by hand.
    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
    }

    #[test]
    fn the_header_is_magic_version_and_timestamp() {
        let mut o = Vec::new();
        header(&mut o, 0x0102_0304_0506_0708);
        assert_eq!(o, hex("55 4c 6f 67 01 12 35 01  08 07 06 05 04 03 02 01"));
    }

    #[test]
    fn flag_bits_are_40_bytes_after_the_message_header() {
        let mut o = Vec::new();
        flag_bits(&mut o, [COMPAT_DEFAULT_PARAMETERS, 0, 0, 0, 0, 0, 0, 0], [0; 8]);
        let mut want = hex("28 00 42  01 00 00 00 00 00 00 00  00 00 00 00 00 00 00 00");
        want.extend([0u8; 24]);
        assert_eq!(o, want);
    }

    #[test]
    fn a_format_is_name_colon_typed_fields() {
        let mut o = Vec::new();
        format(&mut o, "t", &[f(Ty::U64, "timestamp"), arr(Ty::F32, 2, "q")]).unwrap();
        let s = b"t:uint64_t timestamp;float[2] q;";
        let mut want = vec![s.len() as u8, 0, b'F'];
        want.extend_from_slice(s);
        assert_eq!(o, want);
        assert_eq!(size_of(&[f(Ty::U64, "timestamp"), arr(Ty::F32, 2, "q")]), 16);
    }

    #[test]
    fn info_and_parameters_carry_a_typed_key() {
        let mut o = Vec::new();
        info_str(&mut o, "sys_name", "PX").unwrap();
        // key "char[2] sys_name" (16 bytes), value "PX": 1 + 16 + 2 = 19
        let mut want = hex("13 00 49 10");
        want.extend_from_slice(b"char[2] sys_namePX");
        assert_eq!(o, want);

        let mut o = Vec::new();
        param(&mut o, "A", ParamValue::Int32(-2)).unwrap();
        let mut want = hex("0e 00 50 09");
        want.extend_from_slice(b"int32_t A");
        want.extend(hex("fe ff ff ff"));
        assert_eq!(o, want);

        let mut o = Vec::new();
        param_default(&mut o, DEFAULT_SYSTEM | DEFAULT_CONFIGURATION, "B", ParamValue::Float(1.0)).unwrap();
        let mut want = hex("0d 00 51 03 07");
        want.extend_from_slice(b"float B");
        want.extend(hex("00 00 80 3f"));
        assert_eq!(o, want);

        let mut o = Vec::new();
        info_i32(&mut o, "time_ref_utc", 3600).unwrap();
        let mut want = hex("19 00 49 14");
        want.extend_from_slice(b"int32_t time_ref_utc");
        want.extend(hex("10 0e 00 00"));
        assert_eq!(o, want);
    }

    #[test]
    fn subscription_data_string_sync_and_dropout() {
        let mut o = Vec::new();
        add_subscription(&mut o, 0, 0x0203, "ab").unwrap();
        assert_eq!(o, hex("05 00 41  00 03 02 61 62"));

        let mut o = Vec::new();
        data(&mut o, 7, &[1, 2, 3]).unwrap();
        assert_eq!(o, hex("05 00 44  07 00 01 02 03"));

        let mut o = Vec::new();
        logged_string(&mut o, 4, 0x10, "hi");
        assert_eq!(o, hex("0b 00 4c  34 10 00 00 00 00 00 00 00 68 69"));

        let mut o = Vec::new();
        sync(&mut o);
        assert_eq!(o, hex("08 00 53  2f 73 13 20 25 0c bb 12"));

        let mut o = Vec::new();
        dropout(&mut o, 250);
        dropout(&mut o, 1 << 20);
        assert_eq!(o, hex("02 00 4f  fa 00  02 00 4f  ff ff"));
    }

    #[test]
    fn a_message_too_long_is_refused_and_leaves_nothing() {
        let mut o = vec![9];
        assert_eq!(data(&mut o, 1, &vec![0; 70_000]), Err(FormatError::TooLong(70_002)));
        assert_eq!(o, vec![9]);
        let long = "x".repeat(300);
        assert!(matches!(param(&mut o, &long, ParamValue::Int32(0)), Err(FormatError::KeyTooLong(_))));
        // a long text is cut to one message, at a character boundary
        let mut o = Vec::new();
        logged_string(&mut o, 9, 0, &"é".repeat(40_000));
        let n = u16::from_le_bytes([o[0], o[1]]) as usize;
        assert_eq!(o.len(), n + 3);
        assert_eq!(o[3], b'7');
        assert!(std::str::from_utf8(&o[12..]).is_ok());
    }

    #[test]
    fn a_payload_follows_its_format() {
        let fields = [f(Ty::U64, "timestamp"), arr(Ty::F32, 2, "xy"), f(Ty::Bool, "ok")];
        let mut p = Payload::new(&fields, Vec::new());
        p.u64(1).f32s(&[1.0, 2.0]);
        assert!(!p.complete());
        p.bool(true);
        assert!(p.complete());
        assert_eq!(p.bytes.len(), size_of(&fields));
        let wrong = std::panic::catch_unwind(|| {
            let mut p = Payload::new(&fields, Vec::new());
            p.u64(1).f64(1.0);
        });
        assert!(wrong.is_err(), "a double where the format has a float is a bug");
    }
}
