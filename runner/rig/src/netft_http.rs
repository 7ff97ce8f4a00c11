//! The Net F/T's HTTP configuration page `netftapi2.xml`, both ways: the emulator renders
//! it and the rig backend reads it at connect, so the calibration the counts are decoded
//! with is the one the box reports. One flat `<netft>` element of `<tag>value</tag>` fields,
//! the names ATI's box serves (and that pynetft and ATI's own demos read): `cfgcpf`/`cfgcpt`
//! counts per force/torque unit, `scfgfu`/`scfgtu` those units, `cfgcalsel`/`cfgcalsn` the
//! active calibration's index and serial, `setcfgsel` the active configuration,
//! `comrdtrate`/`comrdtbsiz` the RDT output rate and buffer size, `runstat` the status word,
//! `runmcl`/`runmco` the monitor-condition latch and its output code. See docs/rig-protocol.md §1.

use model::error::{Result, config_err};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// The page's path on the box.
pub const PAGE: &str = "/netftapi2.xml";

/// The calibration page ATI's demo programs and several drivers read for the counts per unit.
pub const CAL_PAGE: &str = "/netftcalapi.xml";
/// The box's HTTP port.
pub const HTTP_PORT: u16 = 80;
/// Largest page read back, bytes (a real page is about 2 KiB).
const MAX_PAGE: usize = 64 << 10;

/// The fields of `netftapi2.xml` this project writes and reads.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigPage {
    /// `prodname`.
    pub product: String,
    /// `cfgnam`: the active configuration's name.
    pub config_name: String,
    /// `setcfgsel`: the active configuration, 0–15.
    pub config_index: u8,
    /// `cfgcalsel`: the calibration that configuration uses, 0–15.
    pub calibration_index: u8,
    /// `cfgcalsn`: that calibration's serial number.
    pub calibration_serial: String,
    /// `cfgcpf`: counts per force unit.
    pub counts_per_force: f64,
    /// `cfgcpt`: counts per torque unit.
    pub counts_per_torque: f64,
    /// `scfgfu`: the force unit (`N`, `lbf`, `klbf`, `kN`, `kgf`, `gf`).
    pub force_unit: String,
    /// `scfgtu`: the torque unit (`Nm`, `Nmm`, `lbf-in`, `lbf-ft`, `kgf-cm`, `kNm`).
    pub torque_unit: String,
    /// `runrate` and `comrdtrate`: the internal and RDT output rates, Hz.
    pub rdt_rate_hz: f64,
    /// `comrdtbsiz`: records per datagram in buffered mode.
    pub rdt_buffer_records: usize,
    /// `runstat`: the current status word.
    pub status: u32,
    /// `runmcl`: a monitor condition has latched (cleared by RDT command 0x0041).
    pub latched: bool,
    /// `runmco`: the latched condition's output code.
    pub latch_output: u8,
    /// `setbias`: the software bias, counts.
    pub bias: [i32; 6],
}

/// Newtons per force unit of the page (ATI's unit codes 1–6).
pub fn newtons_per(unit: &str) -> Option<f64> {
    Some(match unit {
        "N" => 1.0,
        "lbf" => 4.448_221_615_260_5,
        "klbf" => 4_448.221_615_260_5,
        "kN" => 1_000.0,
        "kgf" => 9.806_65,
        "gf" => 0.009_806_65,
        _ => return None,
    })
}

/// Newton-metres per torque unit of the page.
pub fn newton_metres_per(unit: &str) -> Option<f64> {
    Some(match unit {
        "Nm" | "N-m" => 1.0,
        "Nmm" | "N-mm" => 0.001,
        "lbf-in" => 0.112_984_829_027_616_7,
        "lbf-ft" => 1.355_817_948_331_400_4,
        "kgf-cm" => 0.098_066_5,
        "kNm" | "kN-m" => 1_000.0,
        _ => return None,
    })
}

fn ints(v: &[i32]) -> String {
    v.iter().map(i32::to_string).collect::<Vec<_>>().join(";")
}

/// `s` with `&`, `<` and `>` escaped for XML and HTML text.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

impl ConfigPage {
    /// Counts per newton, from the page's counts per force unit and its unit.
    pub fn counts_per_newton(&self) -> Result<f64> {
        let per = newtons_per(&self.force_unit)
            .ok_or_else(|| config_err(format!("Net F/T: unknown force unit scfgfu '{}'", self.force_unit)))?;
        Ok(self.counts_per_force / per)
    }

    /// Counts per newton-metre, from the page's counts per torque unit and its unit.
    pub fn counts_per_newton_metre(&self) -> Result<f64> {
        let per = newton_metres_per(&self.torque_unit).ok_or_else(|| {
            config_err(format!("Net F/T: unknown torque unit scfgtu '{}'", self.torque_unit))
        })?;
        Ok(self.counts_per_torque / per)
    }

    /// ATI's codes of the force and torque units (`cfgfu`/`calfu`, `cfgtu`/`caltu`; 0 unknown).
    fn unit_codes(&self) -> (u8, u8) {
        let fu = match self.force_unit.as_str() {
            "lbf" => 1,
            "N" => 2,
            "klbf" => 3,
            "kN" => 4,
            "kgf" => 5,
            "gf" => 6,
            _ => 0,
        };
        let tu = match self.torque_unit.as_str() {
            "lbf-in" => 1,
            "lbf-ft" => 2,
            "Nm" => 3,
            "Nmm" => 4,
            "kgf-cm" => 5,
            "kNm" => 6,
            _ => 0,
        };
        (fu, tu)
    }

    /// The calibration page (`netftcalapi.xml`) of the active calibration, with the same
    /// counts per unit as [`ConfigPage::render`]; `calmr` is the range the counts can hold.
    pub fn render_calibration(&self) -> String {
        let (fu, tu) = self.unit_codes();
        let range = |per: f64| format!("{:.1}", f64::from(i32::MAX) / per);
        let (f, t) = (range(self.counts_per_force), range(self.counts_per_torque));
        format!(
            "<?xml version=\"1.0\"?>\n<netcal>\n\
             <calsn>{sn}</calsn><calpn>SI-EMU</calpn><calidx>{cal}</calidx>\n\
             <calfu>{fu}</calfu><caltu>{tu}</caltu><scalfu>{sfu}</scalfu><scaltu>{stu}</scaltu>\n\
             <calcpf>{cpf}</calcpf><calcpt>{cpt}</calcpt>\n\
             <calmr>{f};{f};{f};{t};{t};{t}</calmr>\n\
             </netcal>\n",
            sn = escape(&self.calibration_serial),
            cal = self.calibration_index,
            sfu = escape(&self.force_unit),
            stu = escape(&self.torque_unit),
            cpf = self.counts_per_force,
            cpt = self.counts_per_torque,
        )
    }

    /// The XML document as the box serves it.
    pub fn render(&self) -> String {
        let (fu, tu) = self.unit_codes();
        format!(
            "<?xml version=\"1.0\"?>\n<netft>\n\
             <prodname>{prod}</prodname>\n\
             <runstat>0x{status:08x}</runstat><runrate>{rate}</runrate>\n\
             <runmcl>{latched}</runmcl><runmco>0x{mco:02x}</runmco>\n\
             <cfgnam>{name}</cfgnam><cfgcalsel>{cal}</cfgcalsel><cfgcalsn>{sn}</cfgcalsn>\n\
             <cfgfu>{fu}</cfgfu><cfgtu>{tu}</cfgtu><scfgfu>{sfu}</scfgfu><scfgtu>{stu}</scfgtu>\n\
             <cfgcpf>{cpf}</cfgcpf><cfgcpt>{cpt}</cfgcpt>\n\
             <setcfgsel>{cfg}</setcfgsel><setbias>{bias}</setbias>\n\
             <comrdte>Enabled</comrdte><comrdtrate>{rate}</comrdtrate><comrdtbsiz>{bsiz}</comrdtbsiz>\n\
             </netft>\n",
            prod = escape(&self.product),
            status = self.status,
            rate = self.rdt_rate_hz.round(),
            latched = u8::from(self.latched),
            mco = self.latch_output,
            name = escape(&self.config_name),
            cal = self.calibration_index,
            sn = escape(&self.calibration_serial),
            sfu = escape(&self.force_unit),
            stu = escape(&self.torque_unit),
            cpf = self.counts_per_force,
            cpt = self.counts_per_torque,
            cfg = self.config_index,
            bias = ints(&self.bias),
            bsiz = self.rdt_buffer_records,
        )
    }

    /// Reads the fields back from a page; a missing or malformed field is an error naming it.
    pub fn parse(xml: &str) -> Result<Self> {
        let text = |tag: &str| -> Result<String> {
            let open = format!("<{tag}>");
            let close = format!("</{tag}>");
            let at =
                xml.find(&open).ok_or_else(|| config_err(format!("Net F/T {PAGE}: no <{tag}> field")))?;
            let rest = &xml[at + open.len()..];
            let end =
                rest.find(&close).ok_or_else(|| config_err(format!("Net F/T {PAGE}: <{tag}> not closed")))?;
            Ok(rest[..end].trim().replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&"))
        };
        fn num<T: std::str::FromStr>(tag: &str, v: String) -> Result<T> {
            v.parse().map_err(|_| config_err(format!("Net F/T {PAGE}: <{tag}> is not a number: '{v}'")))
        }
        let hex = |tag: &str| -> Result<u32> {
            let v = text(tag)?;
            let digits = v.trim_start_matches("0x").trim_start_matches("0X");
            u32::from_str_radix(digits, 16)
                .map_err(|_| config_err(format!("Net F/T {PAGE}: <{tag}> is not a hex word: '{v}'")))
        };
        let opt = |tag: &str| text(tag).ok();
        let counts_per_force: f64 = num("cfgcpf", text("cfgcpf")?)?;
        let counts_per_torque: f64 = num("cfgcpt", text("cfgcpt")?)?;
        for (tag, v) in [("cfgcpf", counts_per_force), ("cfgcpt", counts_per_torque)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(format!("Net F/T {PAGE}: <{tag}> must be > 0, got {v}")));
            }
        }
        let bias = match opt("setbias") {
            None => [0; 6],
            Some(v) => {
                let parts: Vec<i32> = v.split(';').map(|p| p.trim().parse().unwrap_or(0)).collect();
                std::array::from_fn(|i| parts.get(i).copied().unwrap_or(0))
            }
        };
        Ok(Self {
            product: opt("prodname").unwrap_or_default(),
            config_name: opt("cfgnam").unwrap_or_default(),
            config_index: opt("setcfgsel").map_or(Ok(0), |v| num("setcfgsel", v))?,
            calibration_index: num("cfgcalsel", text("cfgcalsel")?)?,
            calibration_serial: text("cfgcalsn")?,
            counts_per_force,
            counts_per_torque,
            force_unit: text("scfgfu")?,
            torque_unit: text("scfgtu")?,
            rdt_rate_hz: opt("comrdtrate").map_or(Ok(0.0), |v| num("comrdtrate", v))?,
            rdt_buffer_records: opt("comrdtbsiz").map_or(Ok(0), |v| num("comrdtbsiz", v))?,
            status: if xml.contains("<runstat>") { hex("runstat")? } else { 0 },
            latched: opt("runmcl").is_some_and(|v| v != "0"),
            latch_output: if xml.contains("<runmco>") { hex("runmco")? as u8 } else { 0 },
            bias,
        })
    }
}

/// GETs `path` from the box at `addr` (HTTP/1.0, `Connection: close`) and returns the body
/// of a 200 answer; every other outcome is an error naming the address.
pub fn get(addr: SocketAddr, path: &str, timeout: Duration) -> Result<String> {
    let url = format!("http://{addr}{path}");
    let io = |source| model::Error::Io { path: format!("Net F/T {url}"), source };
    let mut s = TcpStream::connect_timeout(&addr, timeout).map_err(io)?;
    s.set_read_timeout(Some(timeout)).map_err(io)?;
    s.set_write_timeout(Some(timeout)).map_err(io)?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: {addr}\r\nAccept: */*\r\nConnection: close\r\n\r\n")
        .map_err(io)?;
    let mut buf = Vec::new();
    s.take(MAX_PAGE as u64 + 1).read_to_end(&mut buf).map_err(io)?;
    if buf.len() > MAX_PAGE {
        return Err(config_err(format!("Net F/T {url}: answer longer than {MAX_PAGE} bytes")));
    }
    let text = String::from_utf8_lossy(&buf);
    let (head, body) = text
        .split_once("\r\n\r\n")
        .ok_or_else(|| config_err(format!("Net F/T {url}: not an HTTP answer")))?;
    let status = head.lines().next().unwrap_or("");
    if status.split_whitespace().nth(1) != Some("200") {
        return Err(config_err(format!("Net F/T {url}: answered '{status}'")));
    }
    Ok(body.to_string())
}

/// Reads and parses the box's configuration page.
pub fn read_config(addr: SocketAddr, timeout: Duration) -> Result<ConfigPage> {
    let body = get(addr, PAGE, timeout)?;
    ConfigPage::parse(&body).map_err(|e| config_err(format!("{e} (from http://{addr}{PAGE})")))
}

/// The rated range of the active calibration, from the calibration page's `calmr` (six
/// values `;`-separated, Fx Fy Fz in the page's force unit, Tx Ty Tz in its torque unit):
/// the largest force range, N, and the largest torque range, N m. The units are the
/// configuration page's (`page`), which the calibration page repeats.
pub fn read_range(addr: SocketAddr, page: &ConfigPage, timeout: Duration) -> Result<(f64, f64)> {
    let path = format!("{CAL_PAGE}?index={}", page.calibration_index);
    let body = get(addr, &path, timeout)?;
    let bad = |why: String| config_err(format!("Net F/T {CAL_PAGE}: {why} (from http://{addr}{path})"));
    let (open, close) = ("<calmr>", "</calmr>");
    let at = body.find(open).ok_or_else(|| bad("no <calmr> field".into()))?;
    let rest = &body[at + open.len()..];
    let text = &rest[..rest.find(close).ok_or_else(|| bad("<calmr> not closed".into()))?];
    let mut v = [0.0; 6];
    let mut n = 0;
    for (i, part) in text.split(';').enumerate() {
        let x: f64 = part
            .trim()
            .parse()
            .map_err(|_| bad(format!("<calmr> value {} is not a number: '{part}'", i + 1)))?;
        if i >= 6 || !(x.is_finite() && x > 0.0) {
            return Err(bad(format!("<calmr> must be six numbers > 0, got '{text}'")));
        }
        v[i] = x;
        n = i + 1;
    }
    if n != 6 {
        return Err(bad(format!("<calmr> must be six numbers > 0, got '{text}'")));
    }
    let per_n = page.counts_per_newton()? / page.counts_per_force;
    let per_nm = page.counts_per_newton_metre()? / page.counts_per_torque;
    Ok((
        v[..3].iter().fold(0.0, |a: f64, &b| a.max(b)) / per_n,
        v[3..].iter().fold(0.0, |a: f64, &b| a.max(b)) / per_nm,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn page() -> ConfigPage {
        ConfigPage {
            product: "Net F/T".into(),
            config_name: "hssv & co".into(),
            config_index: 2,
            calibration_index: 1,
            calibration_serial: "FT01234".into(),
            counts_per_force: 1_000_000.0,
            counts_per_torque: 1_000.0,
            force_unit: "N".into(),
            torque_unit: "Nmm".into(),
            rdt_rate_hz: 1000.0,
            rdt_buffer_records: 10,
            status: 0x8000_0001,
            latched: true,
            latch_output: 3,
            bias: [1, -2, 3, -4, 5, -6],
        }
    }

    #[test]
    fn a_rendered_page_parses_back_to_the_same_fields() {
        let p = page();
        assert_eq!(ConfigPage::parse(&p.render()).unwrap(), p);
        // Counts per N m from counts per N mm: 1000 counts/N mm = 1e6 counts/N m.
        assert!((p.counts_per_newton_metre().unwrap() - 1e6).abs() < 1e-6);
        assert_eq!(p.counts_per_newton().unwrap(), 1e6);
    }

    #[test]
    fn a_live_box_page_is_read() {
        // Trimmed from a real box's page: fields this reader does not use are skipped.
        let xml = "<?xml version=\"1.0\"?><netft><runstat>0x00000000</runstat><runrate>7000</runrate>\
                   <cfgnam>empty</cfgnam><cfgcalsel>0</cfgcalsel><cfgcalsn>FT27462</cfgcalsn>\
                   <scfgfu>lbf</scfgfu><scfgtu>lbf-in</scfgtu><cfgtfx>0;0;132.710;0;0;0</cfgtfx>\
                   <cfgcpf>1000000</cfgcpf><cfgcpt>1000000</cfgcpt><setcfgsel>0</setcfgsel>\
                   <setbias>745;17;447;184;-596;-253</setbias><comrdtrate>100</comrdtrate></netft>";
        let p = ConfigPage::parse(xml).unwrap();
        assert_eq!(p.calibration_serial, "FT27462");
        assert_eq!(p.bias[0], 745);
        assert!((p.counts_per_newton().unwrap() - 1e6 / 4.448_221_615_260_5).abs() < 1e-6);
    }

    #[test]
    fn missing_or_bad_fields_are_named() {
        let xml = page().render();
        let e = ConfigPage::parse(&xml.replace("<cfgcpf>1000000</cfgcpf>", "")).unwrap_err();
        assert!(e.to_string().contains("<cfgcpf>"), "{e}");
        let e = ConfigPage::parse(&xml.replace("<cfgcpt>1000</cfgcpt>", "<cfgcpt>-1</cfgcpt>")).unwrap_err();
        assert!(e.to_string().contains("cfgcpt") && e.to_string().contains("-1"), "{e}");
        let odd = ConfigPage { force_unit: "slug".into(), ..page() };
        assert!(odd.counts_per_newton().unwrap_err().to_string().contains("slug"));
    }
}
