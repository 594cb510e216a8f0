//! Runtime dispatch to an AVX2 build of the frame's hot loops (issue 8, item 6).
//!
//! The crate is built for x86-64-v2 (SSE4.2), which every x86-64 CPU of the last fifteen
//! years runs. Where the CPU also has AVX2, the kernels wrapped by [`avx2_dispatch!`] run in
//! a clone compiled for it: the loops that vectorise then do eight lanes at a time instead of
//! four. The clone does the same float operations in the same order (LLVM never fuses a
//! multiply and an add that Rust did not write as `mul_add`, and there is none), so it gives
//! the same bytes (tested; `--no-avx2` switches it off to measure it).

/// Whether this CPU has every feature the AVX2 clones are compiled for.
pub fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("bmi1")
            && std::is_x86_feature_detected!("bmi2")
            && std::is_x86_feature_detected!("lzcnt")
            && std::is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `fn $name(avx2: bool, args..)`, which calls `$kernel(args..)`: in a clone compiled
/// for AVX2 (and the bit instructions of the same CPUs) when `avx2`, as built otherwise. The
/// clone covers what inlines into it, so the kernel and the functions it calls that should be
/// in the clone are `#[inline(always)]`; the rest runs as built. Callers pass `avx2` true only
/// where [`avx2_available`] is, and the clone asserts it again.
#[macro_export]
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? = $kernel:path;) => {
        $(#[$m])*
        $vis fn $name(avx2: bool, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
            fn clone($($arg: $ty),*) $(-> $ret)? {
                $kernel($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                assert!($crate::simd::avx2_available(), "the AVX2 clone was asked for on a CPU without AVX2");
                // Safety: the assertion above checked that this CPU has every feature `clone`
                // is compiled for, so none of its instructions can be illegal here.
                return unsafe { clone($($arg),*) };
            }
            $kernel($($arg),*)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vectorisable loop of the kind the frame runs.
    #[inline(always)]
    fn kernel(v: &mut [f32]) {
        for (i, x) in v.iter_mut().enumerate() {
            let t = i as f32 * 0.37;
            *x = (t * 1.5 + 0.25).sqrt() / (1.0 + t * t);
        }
    }

    crate::avx2_dispatch! {
        fn run(v: &mut [f32]) = kernel;
    }

    #[test]
    fn both_builds_give_the_same_bits() {
        let (mut a, mut b) = (vec![0.0; 1000], vec![0.0; 1000]);
        run(false, &mut a);
        run(avx2_available(), &mut b);
        assert_eq!(
            a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }
}
