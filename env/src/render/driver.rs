//! How the renderer opens its graphics driver: Vulkan first, in a link-map
//! namespace of its own on Linux with glibc; GL only where no Vulkan adapter is.
//!
//! Mesa's software Vulkan driver, lavapipe, links `libLLVM-15.so.1`. A process
//! that loads a second LLVM, such as triton's `libtriton.so` (PyTorch's
//! `torch.compile` and optimizers) with LLVM linked in statically and its symbols
//! exported, crashes in that library's static initialisers when its LLVM calls
//! bind to the driver's LLVM instead of its own. Two things let them bind:
//! - Mesa's EGL opens its driver, and with it libLLVM, `RTLD_GLOBAL`, so
//!   initialising wgpu's GL backend at all puts LLVM in the global scope, where
//!   every later library's symbols are looked up first. GL is therefore only
//!   initialised when Vulkan gives no adapter (or `WGPU_BACKEND=gl` asks for it).
//! - Any LLVM already in the global scope (another program's EGL, a library
//!   loaded `RTLD_GLOBAL`) would take lavapipe's own LLVM calls. Loading the
//!   Vulkan loader with `dlmopen(LM_ID_NEWLM, "libvulkan.so.1")` puts it, the
//!   driver and everything they link (LLVM, libstdc++, a copy of libc) in a
//!   namespace of their own: no symbol binds across it, in either direction,
//!   whatever the import order. wgpu gets the loader's `vkGetInstanceProcAddr`
//!   as an `ash::Entry`; every other Vulkan call goes through that pointer.
//!
//! The namespace is opened once a process and never closed; every
//! [`Renderer`](super::Renderer) after the first reuses it. Its cost is in
//! docs/speed.md ("The Vulkan driver's namespace").

#[cfg(all(target_os = "linux", target_env = "gnu"))]
use {
    ash::vk,
    std::ffi::{c_char, CStr},
    std::sync::OnceLock,
    wgpu::hal::vulkan,
};

/// Where the Vulkan loader and driver are loaded ([`Renderer::with_namespace`](super::Renderer::with_namespace)).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VulkanNamespace {
    /// A link-map namespace of their own (`dlmopen`), safe beside any other LLVM
    /// in the process. What [`Renderer::new`](super::Renderer::new) uses on Linux
    /// with glibc, unless `ODIP_VULKAN_NAMESPACE=shared`.
    Own,
    /// The process's namespace, as wgpu loads them itself (`dlopen`). What other
    /// platforms use.
    Shared,
}

impl VulkanNamespace {
    /// [`VulkanNamespace::Own`] where supported, unless the environment variable
    /// `ODIP_VULKAN_NAMESPACE` is `shared`.
    pub fn from_env() -> VulkanNamespace {
        let shared = std::env::var("ODIP_VULKAN_NAMESPACE").is_ok_and(|v| v.eq_ignore_ascii_case("shared"));
        if shared || !cfg!(all(target_os = "linux", target_env = "gnu")) {
            VulkanNamespace::Shared
        } else {
            VulkanNamespace::Own
        }
    }
}

/// The adapter `Renderer` draws with, and where its Vulkan driver was loaded
/// (`None`: not Vulkan).
pub(super) struct Opened {
    pub(super) adapter: wgpu::Adapter,
    pub(super) namespace: Option<VulkanNamespace>,
}

/// Opens the first adapter of `desc.backends`, Vulkan before GL; GL's backend
/// is not even initialised when Vulkan gives an adapter. `namespace` is where
/// the Vulkan loader goes; `Own` falls back to `Shared` where `dlmopen` fails.
pub(super) fn open_adapter(desc: &wgpu::InstanceDescriptor, namespace: VulkanNamespace) -> Result<Opened, String> {
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = namespace; // only Linux with glibc has dlmopen
    let mut why = Vec::new();
    let request = |instance: wgpu::Instance| pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default())).map_err(|e| e.to_string());
    if desc.backends.contains(wgpu::Backends::VULKAN) {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        if namespace == VulkanNamespace::Own {
            match own_namespace_instance(desc).and_then(request) {
                Ok(adapter) => return Ok(Opened { adapter, namespace: Some(VulkanNamespace::Own) }),
                Err(e) => why.push(format!("Vulkan in its own namespace: {e}")),
            }
        }
        let vulkan = with_backends(desc, wgpu::Backends::VULKAN);
        match request(wgpu::Instance::new(vulkan)) {
            Ok(adapter) => return Ok(Opened { adapter, namespace: Some(VulkanNamespace::Shared) }),
            Err(e) => why.push(format!("Vulkan: {e}")),
        }
    }
    let rest = desc.backends - wgpu::Backends::VULKAN;
    if !rest.is_empty() {
        match request(wgpu::Instance::new(with_backends(desc, rest))) {
            Ok(adapter) => return Ok(Opened { adapter, namespace: None }),
            Err(e) => why.push(format!("{rest:?}: {e}")),
        }
    }
    if why.is_empty() {
        why.push(format!("no backend enabled (backends {:?})", desc.backends));
    }
    Err(why.join("; "))
}

/// `desc` with other backends (the descriptor is not `Clone`).
fn with_backends(desc: &wgpu::InstanceDescriptor, backends: wgpu::Backends) -> wgpu::InstanceDescriptor {
    wgpu::InstanceDescriptor {
        backends,
        flags: desc.flags,
        memory_budget_thresholds: desc.memory_budget_thresholds,
        backend_options: desc.backend_options.clone(),
        display: None,
    }
}

/// The loader opened in a namespace of its own, with what the namespace's libc
/// needs from each thread that calls into it.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
struct Loader {
    get_instance_proc_addr: vk::PFN_vkGetInstanceProcAddr,
    /// The namespace's libc `__ctype_init`: see [`enter_thread`].
    ctype_init: unsafe extern "C" fn(),
    /// The namespace libc's `__environ`: see [`share_environment`].
    environ: *mut *const *const c_char,
}

// SAFETY: function pointers and the address of a libc global, valid for the process.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
unsafe impl Send for Loader {}
#[cfg(all(target_os = "linux", target_env = "gnu"))]
unsafe impl Sync for Loader {}

/// The loader in its own namespace, opened on the first call, or why it could
/// not be (no `libvulkan.so.1`, or a libc without what the namespace needs).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn loader() -> Result<&'static Loader, String> {
    // SAFETY: open_loader only calls the dynamic linker.
    LOADED.get_or_init(|| unsafe { open_loader() }).as_ref().map_err(Clone::clone)
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
static LOADED: OnceLock<Result<Loader, String>> = OnceLock::new();

#[cfg(all(target_os = "linux", target_env = "gnu"))]
unsafe fn open_loader() -> Result<Loader, String> {
    /// glibc's `RTLD_DI_LMID` request of `dlinfo` (not in the libc crate).
    const RTLD_DI_LMID: libc::c_int = 1;
    let sym = |handle: *mut libc::c_void, name: &CStr, what: &str| {
        // SAFETY: a live handle and a NUL-terminated name.
        let p = unsafe { libc::dlsym(handle, name.as_ptr()) };
        if p.is_null() {
            Err(format!("{what} has no {}: {}", name.to_string_lossy(), dl_error()))
        } else {
            Ok(p)
        }
    };
    // SAFETY (this block): dl* calls with NUL-terminated strings and live handles;
    // the handles are never closed, so every pointer stays valid for the process.
    unsafe {
        let vulkan = libc::dlmopen(libc::LM_ID_NEWLM, c"libvulkan.so.1".as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL);
        if vulkan.is_null() {
            return Err(format!("dlmopen(LM_ID_NEWLM, libvulkan.so.1): {}", dl_error()));
        }
        let gipa = sym(vulkan, c"vkGetInstanceProcAddr", "libvulkan.so.1")?;
        let mut lmid: libc::Lmid_t = 0;
        if libc::dlinfo(vulkan, RTLD_DI_LMID, (&mut lmid as *mut libc::Lmid_t).cast()) != 0 {
            return Err(format!("dlinfo(RTLD_DI_LMID): {}", dl_error()));
        }
        let ns_libc = libc::dlmopen(lmid, c"libc.so.6".as_ptr(), libc::RTLD_NOW | libc::RTLD_NOLOAD);
        if ns_libc.is_null() {
            return Err(format!("the namespace's libc.so.6: {}", dl_error()));
        }
        let loader = Loader {
            get_instance_proc_addr: std::mem::transmute::<*mut libc::c_void, vk::PFN_vkGetInstanceProcAddr>(gipa),
            ctype_init: std::mem::transmute::<*mut libc::c_void, unsafe extern "C" fn()>(sym(ns_libc, c"__ctype_init", "the namespace's libc")?),
            environ: sym(ns_libc, c"__environ", "the namespace's libc")?.cast(),
        };
        Ok(loader)
    }
}

/// Makes the calling thread ready to call into the driver's namespace. Call it
/// before every call that may reach the driver (the renderer's methods do).
///
/// glibc sets up a thread's `<ctype.h>` tables (`toupper`, `isspace`, ...) only
/// in the libc that created the thread: in the namespace's libc they stay NULL
/// on every thread but the main one, and the loader's first `tolower` on, say,
/// a Python worker thread would crash. The namespace libc's own
/// `__ctype_init` sets them, once a thread; the driver's own threads are created
/// by that libc and need nothing.
pub(super) fn enter_thread() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        thread_local!(static READY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) });
        if READY.get() {
            return;
        }
        if let Some(Ok(l)) = LOADED.get() {
            // SAFETY: glibc's per-thread ctype setup, idempotent, for the calling thread.
            unsafe { (l.ctype_init)() };
            READY.set(true);
        }
    }
}

/// Hands the namespace's libc a copy of the process environment.
///
/// The namespace's libc has an `environ` of its own, which starts as the main
/// libc's array at `dlmopen` time. The main libc reallocates (and frees) that
/// array on a later `setenv` (Python's `os.environ[k] = v`), after which the
/// driver's `getenv` would read freed memory. Each renderer therefore points the
/// namespace's `environ` at a snapshot that is never freed: the driver sees the
/// environment as it was when the last renderer was created. A snapshot is
/// leaked only when the environment changed since the last one (a few kB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn share_environment(loader: &Loader) {
    use std::os::unix::ffi::OsStrExt;
    use std::sync::Mutex;
    /// The environment last handed over, as `KEY=VALUE` strings.
    static LAST: Mutex<Option<Vec<std::ffi::CString>>> = Mutex::new(None);
    let now: Vec<std::ffi::CString> =
        std::env::vars_os().filter_map(|(k, v)| std::ffi::CString::new([k.as_bytes(), b"=", v.as_bytes()].concat()).ok()).collect();
    let mut last = LAST.lock().unwrap_or_else(|e| e.into_inner());
    if last.as_ref() == Some(&now) {
        return;
    }
    // Leaked on purpose: the driver may read them at any time from now on.
    let strings: &'static [std::ffi::CString] = Vec::leak(now.clone());
    let array: &'static [*const c_char] = Vec::leak(strings.iter().map(|s| s.as_ptr()).chain([std::ptr::null()]).collect());
    // SAFETY: `environ` is the namespace libc's `__environ`; the array is
    // NULL-terminated and lives for the rest of the process.
    unsafe { loader.environ.write(array.as_ptr()) };
    *last = Some(now);
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn dl_error() -> String {
    // SAFETY: dlerror returns NULL or a NUL-terminated string valid until the next dl* call.
    let msg = unsafe { libc::dlerror() };
    if msg.is_null() {
        "unknown error".into()
    } else {
        unsafe { CStr::from_ptr(msg) }.to_string_lossy().into_owned()
    }
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn vk_err(what: &str, e: impl std::fmt::Display) -> String {
    format!("{what}: {e}")
}

/// A wgpu instance of the Vulkan backend alone, driven by the loader in its own
/// namespace. Creates the `VkInstance` as wgpu-hal's own `Instance::init` does
/// (the same API version, extensions and flags), less the debug messenger,
/// which only forwards driver messages to `log`.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn own_namespace_instance(desc: &wgpu::InstanceDescriptor) -> Result<wgpu::Instance, String> {
    let loader = loader()?;
    enter_thread();
    share_environment(loader);
    let get_instance_proc_addr = loader.get_instance_proc_addr;
    // SAFETY: the pointer is the loader's vkGetInstanceProcAddr, valid for the process.
    let entry = unsafe { ash::Entry::from_static_fn(ash::StaticFn { get_instance_proc_addr }) };
    let version = match unsafe { entry.try_enumerate_instance_version() } {
        Ok(Some(v)) => v,
        Ok(None) => vk::API_VERSION_1_0,
        Err(e) => return Err(vk_err("vkEnumerateInstanceVersion", e)),
    };
    let extensions = vulkan::Instance::desired_extensions(&entry, version, desc.flags).map_err(|e| vk_err("instance extensions", e))?;
    let layers = unsafe { entry.enumerate_instance_layer_properties() }.map_err(|e| vk_err("vkEnumerateInstanceLayerProperties", e))?;
    let has_nv_optimus = layers.iter().any(|l| l.layer_name_as_c_str() == Ok(c"VK_LAYER_NV_optimus"));
    let app_info = vk::ApplicationInfo::default()
        .application_name(c"odip")
        .application_version(1)
        .engine_name(c"wgpu-hal")
        .engine_version(2)
        .api_version(if version < vk::API_VERSION_1_1 { vk::API_VERSION_1_0 } else { vk::API_VERSION_1_3 });
    let names: Vec<*const c_char> = extensions.iter().map(|e| e.as_ptr()).collect();
    let mut flags = vk::InstanceCreateFlags::empty();
    if extensions.contains(&ash::khr::portability_enumeration::NAME) {
        flags |= vk::InstanceCreateFlags::ENUMERATE_PORTABILITY_KHR;
    }
    let info = vk::InstanceCreateInfo::default().flags(flags).application_info(&app_info).enabled_extension_names(&names);
    // SAFETY: `info` and the strings it points to outlive the call.
    let raw = unsafe { entry.create_instance(&info, None) }.map_err(|e| vk_err("vkCreateInstance", e))?;
    // SAFETY: `raw` was created from `entry` with `version`, `extensions` and
    // `desc.flags`, as from_raw requires; wgpu-hal takes ownership of it.
    let hal = unsafe { vulkan::Instance::from_raw(entry, raw, version, 0, None, extensions, desc.flags, desc.memory_budget_thresholds, has_nv_optimus, None) }
        .map_err(|e| vk_err("wgpu-hal Vulkan instance", e))?;
    // SAFETY: `hal` is a valid Vulkan instance, now owned by wgpu.
    Ok(unsafe { wgpu::Instance::from_hal::<wgpu::hal::api::Vulkan>(hal) })
}
