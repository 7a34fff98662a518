//! Run-time choice of the AVX2 build of a CPU loop.
//!
//! [`avx2_dispatch!`] defines a function whose body is compiled twice, once for the
//! baseline processor and once with AVX2 enabled, and runs the AVX2 build where the
//! processor has it. Rust never contracts a multiply and an add into one fused operation
//! unless asked (`mul_add`), so both builds perform the same IEEE operations in the same
//! order: the same bits on every processor, only faster where AVX2 is present. Helpers
//! the body calls must be `#[inline(always)]` to be compiled into the AVX2 build.

/// `avx2_dispatch! { fn name(arg: Type, ...) -> Ret { body } }` (see the module docs);
/// the arguments are plain names.
macro_rules! avx2_dispatch {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
    ) => {
        $(#[$meta])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: AVX2 is present (checked just above).
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

pub(crate) use avx2_dispatch;
