//! What an exported controller package is, as its users name it: the language and float
//! type it is printed in, which controller it holds, and the C flags it is promised to
//! compile under. Shared by the generator that writes packages (`codegen::export`) and
//! the closed-loop check that runs them (`verify::export_check`).

use crate::KernelId;

/// The language a kernel body is printed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dialect {
    /// Rust (`let` bindings, methods from `std` for the host kernels).
    Rust,
    /// C99 (`const` declarations, helper functions instead of `math.h`).
    C,
}

impl Dialect {
    /// `Rust` or `C99`.
    pub fn name(self) -> &'static str {
        match self {
            Dialect::Rust => "Rust",
            Dialect::C => "C99",
        }
    }
}

/// The floating-point type of a printed kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Float {
    /// IEEE binary64.
    F64,
    /// IEEE binary32: literals are rounded to the nearest `f32` once, at generation.
    F32,
}

impl Float {
    /// The type's name in `dialect`.
    pub fn type_name(self, dialect: Dialect) -> &'static str {
        match (dialect, self) {
            (Dialect::Rust, Float::F64) => "f64",
            (Dialect::Rust, Float::F32) => "f32",
            (Dialect::C, Float::F64) => "double",
            (Dialect::C, Float::F32) => "float",
        }
    }

    /// `f64` or `f32`.
    pub fn name(self) -> &'static str {
        self.type_name(Dialect::Rust)
    }
}

/// Which controller is exported.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControllerKind {
    /// The ideal controller (eqs 28-31): parameters known, no state.
    Ideal,
    /// The adaptive controller and law (eqs 38-41).
    Adaptive,
}

impl ControllerKind {
    /// `ideal` or `adaptive`.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Ideal => "ideal",
            ControllerKind::Adaptive => "adaptive",
        }
    }

    /// The kernel the package's controller step is printed from.
    pub fn kernel(self) -> KernelId {
        match self {
            ControllerKind::Ideal => KernelId::IdealControl,
            ControllerKind::Adaptive => KernelId::AdaptiveLawTerms,
        }
    }
}

/// The flags the C export is checked with (and promised to compile under).
pub const STRICT_C_FLAGS: [&str; 8] = [
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    // on a single-precision FPU a promotion to double is a software double
    "-Wdouble-promotion",
    "-Wconversion",
];
