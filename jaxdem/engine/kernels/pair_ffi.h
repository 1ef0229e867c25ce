// The pair kernel's FFI signature after its context (kernels/pair_kernel.py's ffi_call):
// the arguments, results and attributes the CPU (pairs.cc) and CUDA (pairs.cu) handlers
// bind alike.  Include after xla/ffi/api/ffi.h, with ``ffi`` naming xla::ffi.

#pragma once

#define JAXDEM_PAIR_SIGNATURE(DT)                                                         \
  .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<ffi::PRED>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>() \
      .Arg<ffi::Buffer<ffi::U32>>().Arg<ffi::Buffer<ffi::U32>>()                               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<DT>>()                                                                  \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()                    \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<DT>>()                                     \
      .Attr<int64_t>("normal").Attr<int64_t>("damping").Attr<int64_t>("tangential")            \
      .Attr<int64_t>("touch").Attr<int64_t>("clamp").Attr<int64_t>("has_body")                 \
      .Attr<int64_t>("n_copies").Attr<int64_t>("n_materials")
