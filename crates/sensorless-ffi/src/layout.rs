//! The C view of the ABI's structs: each field's name, offset and size as Rust lays it out, and the
//! struct as a sequence of 32-bit words.
//!
//! Every field of `sl_settings_t`, `sl_sample_t` and `sl_output_t` is a `float` or a `uint32_t`, so a
//! struct is exactly its fields' words in order, with no padding. That makes two checks simple: a test
//! compiles the header with a `_Static_assert` per field offset taken from [`CStruct::FIELDS`], and the
//! replay test exchanges structs with a C program as the hex of their words, bit-exact.

/// One field of a `#[repr(C)]` struct.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldLayout {
    /// The field's name, the same in Rust and in the header.
    pub name: &'static str,
    /// Its offset (bytes), as `offsetof` must report it.
    pub offset: usize,
    /// Its size (bytes).
    pub size: usize,
}

/// A field type that is one 32-bit word: `float` or `uint32_t`.
pub trait Word: Copy {
    /// The word's bits.
    fn to_word(self) -> u32;
    /// The value of these bits.
    fn from_word(word: u32) -> Self;
}

impl Word for f32 {
    fn to_word(self) -> u32 {
        self.to_bits()
    }
    fn from_word(word: u32) -> Self {
        f32::from_bits(word)
    }
}

impl Word for u32 {
    fn to_word(self) -> u32 {
        self
    }
    fn from_word(word: u32) -> Self {
        word
    }
}

/// A struct of the header made only of 32-bit words.
pub trait CStruct: Sized {
    /// Its name in the header (`sl_output_t`, ...).
    const C_NAME: &'static str;
    /// Its fields in declaration order.
    const FIELDS: &'static [FieldLayout];

    /// Calls `f` with each field's name and word, in declaration order.
    fn for_each_word(&self, f: &mut dyn FnMut(&'static str, u32));

    /// The struct from its words in declaration order; `None` when `words` runs out first.
    fn from_words(words: &mut dyn Iterator<Item = u32>) -> Option<Self>;
}

/// Declares a `#[repr(C)]` struct of words and its [`CStruct`] description from one field list.
macro_rules! c_struct {
    (
        $(#[$meta:meta])*
        pub struct $name:ident as $c_name:literal {
            $($(#[$field_meta:meta])* pub $field:ident: $ty:ty,)+
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            $($(#[$field_meta])* pub $field: $ty,)+
        }

        impl $crate::layout::CStruct for $name {
            const C_NAME: &'static str = $c_name;
            const FIELDS: &'static [$crate::layout::FieldLayout] = &[$($crate::layout::FieldLayout {
                name: stringify!($field),
                offset: core::mem::offset_of!($name, $field),
                size: core::mem::size_of::<$ty>(),
            }),+];

            fn for_each_word(&self, f: &mut dyn FnMut(&'static str, u32)) {
                $(f(stringify!($field), $crate::layout::Word::to_word(self.$field));)+
            }

            fn from_words(words: &mut dyn Iterator<Item = u32>) -> Option<Self> {
                Some(Self { $($field: $crate::layout::Word::from_word(words.next()?),)+ })
            }
        }

        // A struct of words has no padding: its size is its fields'.
        const _: () = assert!(
            core::mem::size_of::<$name>() == 4 * <$name as $crate::layout::CStruct>::FIELDS.len()
        );
    };
}

pub(crate) use c_struct;
