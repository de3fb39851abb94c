//! The launcher's reads of the run's servers: a failed request is `None`,
//! since a child that is busy or gone is reported elsewhere, by its exit
//! status.

use lcx_proto::server_api::{ObservationPage, StoredObservation};

/// GET `url` as text; `None` when the request fails or is not a 200.
pub async fn get_text(client: &reqwest::Client, url: &str) -> Option<String> {
    let response = client.get(url).send().await.ok()?;
    if !response.status().is_success() {
        return None;
    }
    response.text().await.ok()
}

/// GET `url` as JSON; `None` when the request or the parse fails.
pub async fn get_json<T: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    url: &str,
) -> Option<T> {
    client.get(url).send().await.ok()?.json().await.ok()
}

/// Every observation the server stored, in storage order, page by page.
pub async fn pull_observations(
    client: &reqwest::Client,
    server: &str,
) -> anyhow::Result<Vec<StoredObservation>> {
    let mut all = Vec::new();
    let mut after = 0;
    loop {
        let url = format!("{server}/observations?after={after}");
        let page: ObservationPage = client
            .get(url)
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        all.extend(page.observations);
        if !page.more {
            return Ok(all);
        }
        after = page.next;
    }
}
