//! plume's runtime in a microcontroller image, and the same searches on the host.
//!
//! On `thumbv7em-none-eabihf` (a Cortex-M4F): cortex-m-rt's reset handler, every buffer in
//! static RAM (`cortex_m::singleton!`, sized by the runtime's `const fn`s), the policies in
//! flash (`include_bytes!`), output and exit through semihosting, a panic handler that reports
//! and exits non-zero. SysTick counts the core clock; under QEMU with `-icount shift=0` a tick
//! of mps2-an386's 25 MHz clock is 40 instructions, so the `I` lines are instructions per span,
//! to 40 instructions.
//!
//! On the host: a plain program that runs [`scenario::run_all`] and prints its `R` lines, which
//! CI compares with the device's, bit for bit.

#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

mod scenario;

#[cfg(target_os = "none")]
mod device {
    use core::sync::atomic::{AtomicU32, Ordering};

    use cortex_m::peripheral::SYST;
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m_rt::{entry, exception};
    use cortex_m_semihosting::{debug, hprintln};

    use crate::scenario::{self, Board, Buffers, CELLS, LOG_TABLE, SCRATCH, TABLE};

    /// SysTick's counter is 24 bits: full periods so far.
    static WRAPS: AtomicU32 = AtomicU32::new(0);
    const PERIOD: u64 = 1 << 24;
    /// Under QEMU with `-icount shift=0` the core runs one instruction per virtual nanosecond,
    /// and SysTick counts mps2-an386's 25 MHz core clock: one tick is 40 instructions, which
    /// is the resolution of every count. On silicon (feature `silicon`) a tick is a cycle.
    const PER_TICK: u64 = if cfg!(feature = "silicon") {
        1
    } else {
        1_000_000_000 / 25_000_000
    };

    #[exception]
    fn SysTick() {
        WRAPS.fetch_add(1, Ordering::Relaxed);
    }

    struct Device;

    impl Board for Device {
        fn line(&mut self, text: &str) {
            hprintln!("{}", text);
        }

        fn unit(&self) -> &'static str {
            if cfg!(feature = "silicon") {
                "core clock cycles"
            } else {
                "instructions (QEMU -icount shift=0, to 40)"
            }
        }

        fn instructions(&mut self) -> Option<u64> {
            // Read the wraps on both sides of the counter: a wrap in between is retried.
            loop {
                let before = WRAPS.load(Ordering::Relaxed);
                let current = u64::from(SYST::get_current());
                if WRAPS.load(Ordering::Relaxed) == before {
                    let ticks = u64::from(before) * PERIOD + (PERIOD - 1 - current);
                    return Some(ticks * PER_TICK);
                }
            }
        }
    }

    /// The stack's high-water mark, by painting: at boot every word between the stack's limit
    /// (`_stack_end`, the end of static RAM) and just below the live frame is set to a
    /// pattern; after the searches, the deepest word that no longer holds it is as far as the
    /// stack ever grew (a lower bound only if some frame wrote the pattern itself).
    mod stack {
        use core::ptr::{read_volatile, write_volatile};

        const PAINT: u32 = 0x5EA5_C0DE;
        /// Left unpainted below the stack pointer at the time of painting: the painting
        /// call's own frame.
        const MARGIN: usize = 256;

        unsafe extern "C" {
            /// The lowest address the stack may use (cortex-m-rt's linker script).
            static _stack_end: u32;
            /// The initial stack pointer, the top of RAM.
            static _stack_start: u32;
        }

        fn bounds() -> (usize, usize) {
            (
                &raw const _stack_end as usize,
                &raw const _stack_start as usize,
            )
        }

        pub fn paint() {
            let (bottom, _) = bounds();
            let top = cortex_m::register::msp::read() as usize - MARGIN;
            for word in (bottom..top).step_by(4) {
                // SAFETY: the words between the stack's limit and below the live frame are
                // RAM that nothing else uses (static data ends at `_stack_end`, and the stack
                // has not grown there yet); the address is 4-aligned (linker script ASSERT).
                unsafe { write_volatile(word as *mut u32, PAINT) };
            }
        }

        /// Bytes of stack used at most since [`paint`], and the stack's size.
        pub fn high_water() -> (usize, usize) {
            let (bottom, top) = bounds();
            let painted = cortex_m::register::msp::read() as usize - MARGIN;
            let untouched = (bottom..painted)
                .step_by(4)
                // SAFETY: as in `paint`: RAM below the live frame, 4-aligned.
                .take_while(|&word| unsafe { read_volatile(word as *const u32) } == PAINT)
                .count();
            (top - bottom - 4 * untouched, top - bottom)
        }
    }

    #[entry]
    fn main() -> ! {
        stack::paint();
        let Some(mut core) = cortex_m::Peripherals::take() else {
            fail("core peripherals taken twice")
        };
        core.SYST.set_clock_source(SystClkSource::Core);
        core.SYST.set_reload((PERIOD - 1) as u32);
        core.SYST.clear_current();
        core.SYST.enable_interrupt();
        core.SYST.enable_counter();
        let table = cortex_m::singleton!(: [f32; TABLE] = [0.0; TABLE]);
        let log_table = cortex_m::singleton!(: [f32; LOG_TABLE] = [0.0; LOG_TABLE]);
        let belief = cortex_m::singleton!(: [f32; CELLS] = [0.0; CELLS]);
        let scratch = cortex_m::singleton!(: [f32; SCRATCH] = [0.0; SCRATCH]);
        let (Some(table), Some(log_table), Some(belief), Some(scratch)) =
            (table, log_table, belief, scratch)
        else {
            fail("static buffers taken twice")
        };
        let mut buffers = Buffers {
            table,
            log_table,
            belief,
            scratch,
        };
        scenario::run_all(&mut Device, &mut buffers);
        let (used, size) = stack::high_water();
        hprintln!("I stack high-water {} bytes of {}", used, size);
        debug::exit(debug::EXIT_SUCCESS);
        loop {
            cortex_m::asm::wfi();
        }
    }

    fn fail(why: &str) -> ! {
        hprintln!("R error {}", why);
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
        hprintln!("R panic {}", info);
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    use scenario::{Board, Buffers, CELLS, LOG_TABLE, SCRATCH, TABLE};

    struct Host;

    impl Board for Host {
        fn line(&mut self, text: &str) {
            println!("{text}");
        }

        fn unit(&self) -> &'static str {
            "none (the host counts nothing)"
        }

        fn instructions(&mut self) -> Option<u64> {
            None
        }
    }

    let (mut table, mut log_table) = (vec![0.0f32; TABLE], vec![0.0f32; LOG_TABLE]);
    let (mut belief, mut scratch) = (vec![0.0f32; CELLS], vec![0.0f32; SCRATCH]);
    scenario::run_all(
        &mut Host,
        &mut Buffers {
            table: &mut table,
            log_table: &mut log_table,
            belief: &mut belief,
            scratch: &mut scratch,
        },
    );
}
