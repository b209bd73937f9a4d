//! The node's parameters: declarations (type, default, description, read-only, range) and a store
//! that validates changes with the rules of rclcpp's `ParameterDescriptor` handling. Pure: the
//! DDS parameter services (`ros::param_services`) and the offline replay (`--set`, `--params`)
//! both go through [`ParamStore`].
//!
//! Rules (rclcpp `node_parameters.cpp`):
//! * undeclared names are refused (no `allow_undeclared_parameters`);
//! * the type is static: setting another type is refused, with one exception — a YAML/CLI
//!   integer given at start-up (`--params-file`, `-p`, `--set`) for a double parameter is taken as
//!   that double (rclcpp would refuse `1` for a double, a common trap when writing parameter
//!   files). At run time (`ros2 param set`) no conversion is made, as in rclcpp;
//! * integer / floating-point ranges as in rclcpp (ends inclusive, `step` 0 = continuous, doubles
//!   compared with a 100-ulp tolerance);
//! * string parameters with a fixed set of choices refuse anything else;
//! * read-only parameters can be set only before [`ParamStore::start`] (from files / CLI).
//!
//! Validation ([`ParamStore::check`]) has no side effects, like rclcpp's on-set callbacks; callers
//! react to accepted changes afterwards (post-set).
//!
//! | file | what |
//! |---|---|
//! | `value.rs` | [`ParamValue`], [`ParamType`], YAML typing of files and command-line values |
//! | `range.rs` | [`NumericRange`] and its rules |
//! | `error.rs` | [`ParamError`], [`SetResult`], [`Origin`] |
//! | `declarations.rs` | the declaration table, one row per parameter, and [`ParamDescriptor`] |
//! | `store.rs` | [`ParamStore`] |
//! | `file.rs` | [`ParamFile`], the `--params-file` reader |
//! | `dump.rs` | the parameter file at the defaults, generated from the table |

mod declarations;
mod dump;
mod error;
mod file;
mod range;
mod store;
mod value;

pub use declarations::{declaration, declarations, Decl, ParamDescriptor, Slot};
pub use dump::defaults_yaml;
pub use error::{Origin, ParamError, SetResult};
pub use file::ParamFile;
pub use range::NumericRange;
pub use store::ParamStore;
pub use value::{parse_assignment, ParamType, ParamValue};
