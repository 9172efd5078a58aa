//! The AMX kernel: tile configuration, the 2 × 2 tile inner loop in `asm!`, release.

use super::CTiles;

/// Palette 1, tiles 0–7 all 16 rows × 64 bytes.
#[repr(C, align(64))]
struct Config([u8; 64]);

static CONFIG: Config = {
    let mut c = [0u8; 64];
    c[0] = 1;
    let mut t = 0;
    while t < 8 {
        c[16 + 2 * t] = 64; // colsb, u16 little-endian
        c[48 + t] = 16; // rows
        t += 1;
    }
    Config(c)
};

/// # Safety
/// AMX must be usable (CPUID + OS permission).
pub unsafe fn load_config() {
    // SAFETY: the caller guarantees AMX; CONFIG is a valid 64-byte tile configuration.
    unsafe {
        std::arch::asm!("ldtilecfg [{0}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly));
    }
}

/// # Safety
/// AMX must be usable.
pub unsafe fn release() {
    // SAFETY: the caller guarantees AMX; tilerelease touches no memory.
    unsafe {
        std::arch::asm!("tilerelease", options(nostack, nomem));
    }
}

/// tmm0..3 = C tiles (0,0) (0,1) (1,0) (1,1), loaded from `ct` (or zeroed), then
/// `kt` steps of: tmm4/5 ← A tiles, tmm6/7 ← B tiles, 4 × tdpbf16ps; stored back.
///
/// # Safety
/// AMX usable and configured by [`load_config`]; `a[i]`, `b[i]` point at `kt`
/// consecutive 1 KiB tiles; every `ct.ptr[t]` at 16 rows of 64 writable bytes at
/// `ct.stride[t]`.
pub unsafe fn kernel_2x2(ct: &CTiles, a: [*const u8; 2], b: [*const u8; 2], kt: usize, acc: bool) {
    let ctp = ct as *const CTiles;
    // SAFETY: the caller guarantees the pointers and the configuration (see above).
    unsafe {
        std::arch::asm!(
            // C tiles: load (accumulate) or zero.
            "test {acc:e}, {acc:e}",
            "jz 2f",
            "mov {p}, [{ct}]",
            "mov {s}, [{ct} + 32]",
            "tileloadd tmm0, [{p} + {s}*1]",
            "mov {p}, [{ct} + 8]",
            "mov {s}, [{ct} + 40]",
            "tileloadd tmm1, [{p} + {s}*1]",
            "mov {p}, [{ct} + 16]",
            "mov {s}, [{ct} + 48]",
            "tileloadd tmm2, [{p} + {s}*1]",
            "mov {p}, [{ct} + 24]",
            "mov {s}, [{ct} + 56]",
            "tileloadd tmm3, [{p} + {s}*1]",
            "jmp 3f",
            "2:",
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            "3:",
            "mov {s}, 64",
            "4:",
            "tileloadd tmm4, [{a0} + {s}*1]",
            "tileloadd tmm6, [{b0} + {s}*1]",
            "tdpbf16ps tmm0, tmm4, tmm6",
            "tileloadd tmm7, [{b1} + {s}*1]",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tileloadd tmm5, [{a1} + {s}*1]",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "add {a0}, 1024",
            "add {a1}, 1024",
            "add {b0}, 1024",
            "add {b1}, 1024",
            "dec {kt}",
            "jnz 4b",
            // Store the C tiles.
            "mov {p}, [{ct}]",
            "mov {s}, [{ct} + 32]",
            "tilestored [{p} + {s}*1], tmm0",
            "mov {p}, [{ct} + 8]",
            "mov {s}, [{ct} + 40]",
            "tilestored [{p} + {s}*1], tmm1",
            "mov {p}, [{ct} + 16]",
            "mov {s}, [{ct} + 48]",
            "tilestored [{p} + {s}*1], tmm2",
            "mov {p}, [{ct} + 24]",
            "mov {s}, [{ct} + 56]",
            "tilestored [{p} + {s}*1], tmm3",
            ct = in(reg) ctp,
            acc = in(reg) u32::from(acc),
            a0 = inout(reg) a[0] => _,
            a1 = inout(reg) a[1] => _,
            b0 = inout(reg) b[0] => _,
            b1 = inout(reg) b[1] => _,
            kt = inout(reg) kt => _,
            p = out(reg) _,
            s = out(reg) _,
            options(nostack),
        );
    }
}
