//! The identifier rule, in one place for both its users: key expressions ([`crate::keys`],
//! which re-exports [`check_id`]) and the messages' validation (`validate.rs`). Camera,
//! robot and planner ids and joint names all follow it.

/// Longest identifier (camera id, robot id, planner id, joint name) accepted.
pub(crate) const MAX_ID_LEN: usize = 64;

/// Checks that `id` is 1 to 64 characters of `[A-Za-z0-9_.-]`: a single key-expression
/// chunk with no wildcard or separator in it.
pub fn check_id(id: &str) -> Result<(), String> {
    if id.is_empty() {
        return Err("is empty".into());
    }
    if id.len() > MAX_ID_LEN {
        return Err(format!(
            "is {} bytes long, more than {}",
            id.len(),
            MAX_ID_LEN
        ));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
    {
        return Err(format!(
            "contains {c:?}; only letters, digits, '_', '-' and '.' are allowed"
        ));
    }
    Ok(())
}
